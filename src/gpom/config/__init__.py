"""Typed settings of ``gpom map`` and ``gpom query``: defaults, then a YAML file, then flags.

:class:`MapConfig` and :class:`QueryConfig` are dataclasses; every setting has a key (dotted for
the sections ``sensor``, ``odometry_noise``, ``model``, ``reader``), a type, a default and a
check. :func:`resolve` layers a YAML file and command-line values over the defaults, rejecting an
unknown key or a bad value with a message that names the file and line (or the flag) and the
key. The resolved settings are written next to the outputs (:func:`dump_config`), so
``gpom map --config OUT/config.yaml`` repeats a run exactly.

Needs PyYAML for files (imported when a file is read or written).
"""

from gpom.config.layers import (
    Layer,
    dump_config,
    load_yaml,
    options_table,
    resolve,
    to_dict,
    validate,
)
from gpom.config.settings import (
    ANIMATIONS,
    HOLD_OUT_PROTOCOLS,
    OUTPUTS,
    POSE_COVARIANCES,
    POSES,
    MapConfig,
    ModelSettings,
    OdometryNoise,
    QueryConfig,
    ReplayConfig,
    SensorSettings,
)

__all__ = [
    "ANIMATIONS",
    "HOLD_OUT_PROTOCOLS",
    "OUTPUTS",
    "POSES",
    "POSE_COVARIANCES",
    "Layer",
    "MapConfig",
    "ModelSettings",
    "OdometryNoise",
    "QueryConfig",
    "ReplayConfig",
    "SensorSettings",
    "dump_config",
    "load_yaml",
    "options_table",
    "resolve",
    "to_dict",
    "validate",
]
