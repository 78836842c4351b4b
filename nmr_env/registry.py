"""Names of controllers and trigger rules, resolved in one place.

``make_controller("paper", nominal=plant)`` and ``make_trigger("dynamic", beta=5.0)`` look the
name up here, in this order:

1. names registered in this process (``register_controller(name, factory)``); ``nmr_env``
   registers its own (``computed_torque``; the trigger rules of :mod:`nmr_env.trigger`);
2. names other installed packages declare through the entry point groups ``nmr_env.controllers``
   and ``nmr_env.triggers`` (``baselines`` declares the paper's controllers there, in
   ``pyproject.toml``), so ``nmr_env`` never imports them;
3. a dotted ``"package.module:factory"`` path, only when the caller passes ``allow_import=True``.

No code from data: a name read from a file (an env's ``trigger`` or ``base_controller`` in a
training config, a model directory's ``config.yaml``, a MARL checkpoint) comes through the env's
configs, which resolve it with ``allow_import=False``, so it can only be a name of 1. or 2.: a
dotted path there is refused before anything is imported (importing a module runs its code, and
``"os:system"`` with ``command: ...`` would be a shell). Code of your own goes in by a Python call:
register it first (``register_trigger("mine", factory)``: the name then works in files too), pass
the object itself (a :class:`~nmr_env.controller.Controller`, a
:class:`~nmr_env.trigger.TriggerConfig`), or ask for the path explicitly
(``make_controller("pkg.mod:factory", allow_import=True)``).

A factory is any callable that takes keyword arguments and returns a controller (a
:class:`nmr_env.controller.Controller`) or a trigger rule (a :class:`nmr_env.trigger.TriggerConfig`).
Controller factories are called with ``nominal=`` (the nominal :class:`~nmr_env.dynamics.RobotParams`
the controller may know) by the env; a controller may carry its own trigger rule as a
``trigger`` attribute (``"paper_continuous"`` does: it updates at every sample).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from importlib import metadata
from typing import Any

__all__ = [
    "CONTROLLERS",
    "TRIGGERS",
    "Registry",
    "make_controller",
    "make_trigger",
    "register_controller",
    "register_trigger",
]


class Registry:
    """Name -> factory, filled by ``register``, by an entry point group, or a dotted path.

    Args:
        kind: what the registry holds, for messages (``"controller"``).
        group: the entry point group other packages register through.
    """

    def __init__(self, kind: str, group: str):
        self.kind = kind
        self.group = group
        self._factories: dict[str, Callable[..., Any]] = {}
        self._entry_points: dict[str, metadata.EntryPoint] | None = None

    def register(self, name: str, factory: Callable[..., Any], *, replace: bool = False) -> None:
        """Register ``factory`` under ``name``; a second registration of a name is an error
        unless ``replace=True``."""
        if not isinstance(name, str) or not name or ":" in name:
            raise ValueError(f"a {self.kind} name must be a non-empty string without ':', got {name!r}")
        if not callable(factory):
            raise TypeError(f"{self.kind} factory for {name!r} must be callable, got {type(factory).__name__}")
        if name in self._factories and not replace:
            raise ValueError(f"{self.kind} {name!r} is already registered (by {self._factories[name]!r}); "
                             "pass replace=True to override it")
        self._factories[name] = factory

    def _discovered(self) -> dict[str, metadata.EntryPoint]:
        if self._entry_points is None:
            self._entry_points = {ep.name: ep for ep in metadata.entry_points(group=self.group)}
        return self._entry_points

    def names(self) -> list[str]:
        """Every name this registry resolves without a dotted path."""
        return sorted(set(self._factories) | set(self._discovered()))

    def factory(self, name: str, *, allow_import: bool = False) -> Callable[..., Any]:
        """The factory of ``name``: registered or from an entry point; a ``module:attribute`` path
        only with ``allow_import=True`` (else it is refused before anything is imported)."""
        if not isinstance(name, str):
            raise TypeError(f"a {self.kind} name must be a string, got {type(name).__name__} {name!r}")
        if name in self._factories:
            return self._factories[name]
        ep = self._discovered().get(name)
        if ep is not None:
            factory = ep.load()
            self._factories[name] = factory
            return factory
        if ":" in name and not allow_import:
            raise ValueError(
                f"{self.kind} {name!r} is a module path, not a name; a path is imported only for a Python "
                f"caller that passes allow_import=True, never from a config, model or checkpoint; known names: "
                f"{self.names()}. From Python, register the factory under a name first "
                "(register_controller, register_trigger), pass the object itself, or pass allow_import=True"
            )
        if ":" in name:
            module, _, attr = name.partition(":")
            try:
                obj = importlib.import_module(module)
                for part in attr.split("."):
                    obj = getattr(obj, part)
            except (ImportError, AttributeError) as e:
                raise ValueError(f"{self.kind} {name!r}: cannot import {attr!r} from {module!r} ({e})") from None
            if not callable(obj):
                raise TypeError(f"{self.kind} {name!r} is not callable")
            return obj
        raise ValueError(
            f"unknown {self.kind} {name!r}; known: {self.names()}. Packages "
            f"register names through the entry point group {self.group!r}; if 'paper' is missing, the "
            "nmr-formation package is not installed (pip install -e .)"
        )

    def make(self, name: str, *, allow_import: bool = False, **kwargs: Any) -> Any:
        """Call the factory of ``name`` (:meth:`factory`) with ``kwargs``."""
        return self.factory(name, allow_import=allow_import)(**kwargs)


CONTROLLERS = Registry("controller", "nmr_env.controllers")
TRIGGERS = Registry("trigger rule", "nmr_env.triggers")


def register_controller(name: str, factory: Callable[..., Any], *, replace: bool = False) -> None:
    """Make ``make_controller(name, **kwargs)`` call ``factory(**kwargs)``."""
    CONTROLLERS.register(name, factory, replace=replace)


def make_controller(name: str, *, allow_import: bool = False, **kwargs: Any) -> Any:
    """The controller registered as ``name`` (or at ``"module:factory"`` with ``allow_import=True``),
    built with ``kwargs``."""
    return CONTROLLERS.make(name, allow_import=allow_import, **kwargs)


def register_trigger(name: str, factory: Callable[..., Any], *, replace: bool = False) -> None:
    """Make ``make_trigger(name, **kwargs)`` call ``factory(**kwargs)``."""
    TRIGGERS.register(name, factory, replace=replace)


def make_trigger(name: str, *, allow_import: bool = False, **kwargs: Any) -> Any:
    """The trigger rule registered as ``name`` (or at ``"module:factory"`` with ``allow_import=True``),
    built with ``kwargs``."""
    return TRIGGERS.make(name, allow_import=allow_import, **kwargs)
