"""Joint control design and tuning (paper section 3.4): PD design, PID tuner, nonlinear verification, plots.

Main entry point: ``tune_configuration(TuningSpec(...)) -> TuningResult``. Names are imported lazily so that
loading ``tuning.criteria`` (the YAML schema) stays cheap.
"""

import importlib

_EXPORTS = {
    "JointTuning": "tuning.api", "TuningResult": "tuning.api", "tune_configuration": "tuning.api",
    "JointGains": "tuning.criteria", "TuningCriteria": "tuning.criteria",
    "TuningSpec": "tuning.criteria", "validate_criteria": "tuning.criteria",
    "validate_spec": "tuning.criteria",
    "JointModel": "tuning.pd_design", "PdDesign": "tuning.pd_design", "design_pd": "tuning.pd_design",
    "joint_models": "tuning.pd_design",
    "PidTuning": "tuning.tuner", "StepMetrics": "tuning.tuner", "analyze_linear": "tuning.tuner",
    "tune_pid": "tuning.tuner",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    """Import the public names on first use."""
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'tuning' has no attribute '{name}'")
