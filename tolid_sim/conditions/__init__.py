"""Adverse conditions (Robo3D's eight corruptions) generated in the simulator: the registry of names,
severities and cited parameters (:mod:`.registry`), and the stages that realise them."""

from .registry import (
    CLEAN,
    CONDITIONS,
    SEVERITIES,
    SEVERITY_NAMES,
    Condition,
    ConditionRef,
    ConditionSet,
    check_distinct,
    condition_ref,
    parse_condition,
    parse_condition_levels,
)

__all__ = [
    "CLEAN",
    "CONDITIONS",
    "SEVERITIES",
    "SEVERITY_NAMES",
    "Condition",
    "ConditionRef",
    "ConditionSet",
    "check_distinct",
    "condition_ref",
    "parse_condition",
    "parse_condition_levels",
]
