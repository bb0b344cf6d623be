"""
Build an estimator or a controller by name from ROS-named parameter values (no rclpy).

``p3at sim`` and ``p3at compare`` use this to build exactly what ``ekf_node``, ``mhe_node``,
``nmpc_node`` and ``dfl_node`` build from the same YAML.
"""

from __future__ import annotations

import importlib
from typing import Any, Mapping

from ..config import from_values, SharedConfig
from ..interfaces import Controller, Estimator

__all__ = ['ESTIMATORS', 'CONTROLLERS', 'make_estimator', 'make_controller']

#: Estimator name -> (module, class, config class).
ESTIMATORS = {'ekf': ('p3at_nmpc.estimation.ekf', 'Ekf', 'EkfConfig'),
              'mhe': ('p3at_nmpc.estimation.mhe', 'Mhe', 'MheConfig')}
#: Controller name -> (module, class, config class).
CONTROLLERS = {'nmpc': ('p3at_nmpc.control.nmpc', 'NmpcController', 'NmpcConfig'),
               'dfl': ('p3at_nmpc.control.dfl', 'DflController', 'DflConfig')}


def _parts(table: Mapping[str, tuple[str, str, str]], name: str) -> tuple[type, type]:
    if name not in table:
        raise ValueError(f'unknown name {name!r}; known: {", ".join(table)}')
    module, cls, config = table[name]
    module = importlib.import_module(module)
    return getattr(module, cls), getattr(module, config)


def make_estimator(name: str, shared: SharedConfig,
                   values: Mapping[str, Any] | None = None) -> Estimator:
    """Return the estimator ``name`` ('ekf' | 'mhe') configured from ``values``."""
    cls, config_cls = _parts(ESTIMATORS, name)
    return cls(shared, from_values(config_cls, values or {}))


def make_controller(name: str, shared: SharedConfig,
                    values: Mapping[str, Any] | None = None) -> Controller:
    """Return the controller ``name`` ('nmpc' | 'dfl') configured from ``values``."""
    cls, config_cls = _parts(CONTROLLERS, name)
    return cls.from_shared(from_values(config_cls, values or {}), shared)
