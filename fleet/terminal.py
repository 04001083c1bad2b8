"""What every command does on the terminal: bad input as one stderr line and exit status 2,
and a progress bar on stderr. Shared by fleet.cli and the commands it registers from other
modules (which may not import fleet.cli)."""

from __future__ import annotations

import sys
from collections.abc import Callable
from functools import wraps
from typing import Any, NoReturn

import click

from fleet.scenario import ScenarioError


def fail(text: str) -> NoReturn:
    """One ``error:`` line on stderr, then exit status 2."""
    click.echo(f"error: {text}", err=True)
    sys.exit(2)


def bad_input(func: Callable[..., Any]) -> Callable[..., Any]:
    """Turn ScenarioError into one stderr line and exit status 2."""

    @wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except ScenarioError as exc:
            fail(str(exc))

    return wrapper


def progress(total: int, quiet: bool, what: str, unit: str = "step"):  # noqa: ANN201
    """A progress bar on stderr: shown after 2 s, never when stderr is not a terminal or with
    --quiet."""
    from tqdm import tqdm

    disable = quiet or not sys.stderr.isatty()
    return tqdm(total=total, desc=what, unit=unit, file=sys.stderr, disable=disable, delay=2.0)


__all__ = ["bad_input", "fail", "progress"]
