"""Tasks given as ``module.path:callable``: the user's own environment, built by their own function.

``cmdp train --task mypkg.envs:make_env`` imports ``mypkg.envs`` and calls ``make_env(**task_kwargs)``; the
callable returns a gymnasium ``Env`` (single-agent algorithms) or a PettingZoo ``ParallelEnv`` (multi-agent).
This module only resolves and calls it and returns whatever it built; :func:`cmdp.envs.make_env` checks that a
single-agent run got a gymnasium Env. Registered gymnasium ids never contain ``:`` after the namespace form
``ns/Name-v0``, so a colon is what tells the two apart.
"""

from __future__ import annotations

import importlib
import inspect
import json
from collections.abc import Callable
from typing import Any

from cmdp.errors import BadInputError


def is_entry_point(task: str) -> bool:
    """True when ``task`` is written ``module.path:callable`` (not a registered gymnasium id)."""
    module, sep, name = task.partition(":")
    return bool(sep) and bool(module) and bool(name)


def resolve(task: str) -> Callable[..., Any]:
    """The callable named by ``module.path:callable`` (a dotted attribute path after the colon works too).

    Raises BadInputError naming the module or attribute that could not be found."""
    if not is_entry_point(task):
        raise BadInputError(f"bad task {task!r}; valid: a registered id, or module.path:callable")
    module_name, _, attr = task.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as err:
        raise BadInputError(f"bad task {task!r}: cannot import module {module_name!r} ({err}); valid: an "
                            "importable module (is its folder on PYTHONPATH?) followed by :callable") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            public = sorted(n for n in dir(obj) if not n.startswith("_") and callable(getattr(obj, n, None)))
            raise BadInputError(f"bad task {task!r}: {module_name!r} has no attribute {attr!r}; valid callables "
                                f"there: {', '.join(public) or '(none)'}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise BadInputError(f"bad task {task!r}: {attr!r} is a {type(obj).__name__}, not a callable")
    return obj


def parse_kwargs(text: str | dict[str, Any]) -> dict[str, Any]:
    """``task_kwargs`` as a dict: a JSON object (``'{"size": 3}'``), a dict, or "" for none."""
    if isinstance(text, dict):
        return dict(text)
    if not text.strip():
        return {}
    try:
        value = json.loads(text)
    except ValueError as err:
        raise BadInputError(f"bad value for task_kwargs: {text!r} is not JSON ({err}); valid: a JSON object "
                            'such as \'{"size": 3}\'') from None
    if not isinstance(value, dict):
        raise BadInputError(f"bad value for task_kwargs: {text!r}; valid: a JSON object such as '{{\"size\": 3}}'")
    return value


def build(task: str, /, **kwargs: Any) -> Any:
    """Call the task's callable with ``kwargs`` and return what it built (an Env, a ParallelEnv, ...)."""
    fn = resolve(task)
    try:
        signature = inspect.signature(fn)
    except (TypeError, ValueError):  # some builtins have none: let the call speak
        signature = None
    if signature is not None:
        try:
            signature.bind(**kwargs)
        except TypeError as err:
            raise BadInputError(f"bad value for task_kwargs: {sorted(kwargs)} for {task} ({err}); valid: the "
                                f"keyword arguments of {task}{signature}") from None
    return fn(**kwargs)
