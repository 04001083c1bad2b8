"""Separation analysis of a run: the detection code now lives in agents.detection (pure, what
each agent runs onboard); its names are re-exported here."""

from agents.detection import (
    Analysis,
    ConflictEvent,
    Detection,
    LoSEvent,
    MinSeparation,
    alert_quality,
    conflict_events,
    intent_based,
    intent_based_run,
    los_events,
    min_separation,
    state_based,
)

__all__ = [
    "Analysis",
    "ConflictEvent",
    "Detection",
    "LoSEvent",
    "MinSeparation",
    "alert_quality",
    "conflict_events",
    "intent_based",
    "intent_based_run",
    "los_events",
    "min_separation",
    "state_based",
]
