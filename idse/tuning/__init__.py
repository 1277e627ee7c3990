"""Joint control design and tuning (paper section 3.4): PD design, PID tuner, nonlinear verification, plots.

Main entry point: ``tune_configuration(TuningSpec(...)) -> TuningResult``. Names are imported lazily so that
loading ``idse.tuning.criteria`` (the YAML schema) stays cheap.
"""

import importlib

_EXPORTS = {
    "JointTuning": "idse.tuning.api", "TuningResult": "idse.tuning.api", "tune_configuration": "idse.tuning.api",
    "JointGains": "idse.tuning.criteria", "TuningCriteria": "idse.tuning.criteria",
    "TuningSpec": "idse.tuning.criteria", "validate_criteria": "idse.tuning.criteria",
    "validate_spec": "idse.tuning.criteria",
    "JointModel": "idse.tuning.pd_design", "PdDesign": "idse.tuning.pd_design", "design_pd": "idse.tuning.pd_design",
    "joint_models": "idse.tuning.pd_design",
    "PidTuning": "idse.tuning.tuner", "StepMetrics": "idse.tuning.tuner", "analyze_linear": "idse.tuning.tuner",
    "tune_pid": "idse.tuning.tuner",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    """Import the public names on first use."""
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'idse.tuning' has no attribute '{name}'")
