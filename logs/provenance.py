"""Run metadata for the log: versions of what produced it and the git revision."""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata
from pathlib import Path

PACKAGES = ("twfleet", "numpy", "scipy", "piqp", "eclipse-zenoh", "mcap", "rerun-sdk", "pymavlink")


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def git_revision(where: Path | None = None) -> str:
    """``git describe --always --dirty`` of the source tree, or "unknown" outside a checkout."""
    where = where or Path(__file__).resolve().parent.parent
    try:
        r = subprocess.run(
            ["git", "-C", str(where), "describe", "--always", "--dirty", "--abbrev=40"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    return r.stdout.strip() if r.returncode == 0 and r.stdout.strip() else "unknown"


def run_metadata(scenario_name: str, source: str, seed: int, aircraft: list[str]) -> dict[str, str]:
    """The MCAP "run" metadata record (string values, as MCAP requires)."""
    meta = {
        "scenario": scenario_name,
        "scenario_source": source,
        "seed": str(seed),
        "aircraft": ",".join(aircraft),
        "git_revision": git_revision(),
    }
    meta.update({f"version.{k}": v for k, v in versions().items()})
    return meta


__all__ = ["git_revision", "run_metadata", "versions"]
