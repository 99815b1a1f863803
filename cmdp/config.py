"""Typed run configuration: the settings every run shares (``TrainConfig``) and helpers that turn any
config dataclass into command-line flags and back.

A run's full configuration (these settings and the algorithm's own dataclass) is saved as ``config.json``
beside its results, and a config file (JSON or TOML) can give any of them.

Every field of a config dataclass (this one and each algorithm's ``Config``) is declared with
:func:`setting`, which keeps its one-line description (and, where the values are a set, the valid ones) in
the field itself; ``cmdp train --help`` shows them and a test refuses a field without a description:

    target_kl: float = setting(0.01, "trust region: 1/2 x'Hx <= target_kl, and the line search's KL bound")
    projection: str = setting("kl", "metric of PCPO's projection: kl (L = H) or l2 (L = I)", choices=("kl", "l2"))
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cmdp.compat import tomllib
from cmdp.errors import BadInputError, choice_error

COST_FORMS = ("undiscounted", "discounted")
COST_DISCOUNTS = ("gamma", "matched")  # the cost advantage's discount (cmdp.surrogates.units.cost_discount)
VECTOR_MODES = ("sync", "async")
DIST_UPDATES = ("learner", "allreduce")  # cmdp.distributed.DIST_UPDATES (kept free of torch here)
# The settings that only an algorithm solving a convex subproblem takes (Algorithm.uses_solver).
SOLVER_SETTINGS = ("solver", "verify_solver", "verify_tolerance", "solver_fallback")

Choices = Sequence[str] | Callable[[], Sequence[str]]


def setting(default: Any, help: str, *, choices: Choices | None = None, metavar: str | None = None,
            default_text: str | None = None) -> Any:
    """A config dataclass field with its command-line description.

    ``help`` is one line saying what the setting is (units, format); ``choices`` the valid values when they
    are a set (a sequence, or a function returning one, called when the flags are built so a registry can
    be read without importing it here); ``metavar`` the value's placeholder in ``--help``; ``default_text``
    replaces the printed default when the stored one means something else (``out = ""``).
    """
    return field(default=default, metadata={"help": help, "choices": choices, "metavar": metavar,
                                            "default_text": default_text})


def _backends() -> tuple[str, ...]:
    from cmdp.solvers.registry import BACKEND_MODULES  # numpy-only; read when the flags are built

    return tuple(BACKEND_MODULES)


def _action_backends() -> tuple[str, ...]:
    from cmdp.solvers.projection import ACTION_BACKENDS  # numpy-only; read when the flags are built

    return ACTION_BACKENDS


def _activations() -> tuple[str, ...]:
    from cmdp.policies.networks import ACTIVATIONS  # torch; read when the flags are built

    return tuple(ACTIVATIONS)


@dataclass
class TrainConfig:
    """Settings shared by every algorithm. Units: steps are environment steps summed over all envs (and ranks)."""

    algo: str = setting("ppo_lag", "algorithm to train (its own settings are the next group of flags)")
    task: str = setting("SafetyHopperVelocity-v1", "registered task id (cmdp benchmark --help lists them), or "
                        "module.path:callable returning your own gymnasium Env (docs/tasks.md)")
    total_steps: int = setting(10_000_000, "environment steps to train for, summed over envs and processes")
    steps_per_epoch: int = setting(20_000, "environment steps per epoch (one policy update each), over all envs")
    num_envs: int = setting(2, "environments stepped side by side in one vector env, per process")
    vector_mode: str = setting("sync", "vector env: sync (one process; suits cheap MuJoCo steps) or async "
                               "(a process per env; pays off when a step is expensive)", choices=VECTOR_MODES)
    seed: int = setting(0, "random seed of the run: the same seed, config and machine give the same progress.csv")
    gamma: float = setting(0.99, "discount factor of rewards and costs, in (0, 1]")
    lam: float = setting(0.95, "GAE lambda of the reward advantage, in [0, 1]")
    lam_c: float = setting(0.95, "GAE lambda of the cost advantage, in [0, 1]")
    task_kwargs: str = setting("", "keyword arguments of the task: a JSON object given to gymnasium.make or to "
                               "the module.path:callable of --task", metavar="JSON", default_text="none")
    cost_keys: str = setting("cost", "info keys whose values are the constraint costs, comma-separated: one "
                             "constraint per key (ep_cost is their sum, ep_cost_<key> each)", metavar="KEY,KEY,...")
    cost_limit: float | tuple[float, ...] = setting(
        25.0, "limit d on the episode cost J_c (in the units of --cost-form), >= 0; with several --cost-keys one "
        "limit per key, comma-separated (or one for all)", metavar="D[,D,...]")
    cost_form: str = setting("undiscounted", "J_c: undiscounted episode cost sum (the benchmarks) or discounted "
                             "sum_t gamma^t c_t (the paper's eq. 10)", choices=COST_FORMS)
    cost_discount: str = setting("gamma", "discount of the cost advantage and cost critic: gamma (--gamma, the "
                                 "anchors') or matched (that of J_c: 1 for --cost-form undiscounted, so the "
                                 "linearised cost sees the step's effect on episode length)", choices=COST_DISCOUNTS)
    hidden: tuple[int, ...] = setting((64, 64), "hidden layer sizes of actor and critics, comma-separated",
                                      metavar="N,N,...")
    activation: str = setting("tanh", "activation of the hidden layers", choices=_activations)
    log_std_init: float = setting(0.0, "initial log standard deviation of a Gaussian policy")
    obs_normalize: bool = setting(True, "normalise observations by running mean and variance")
    out: str = setting("", "run directory for progress.csv, config.json and checkpoints", metavar="DIR",
                       default_text="runs/<algo>-<task>-seed<seed>")
    checkpoint_every: int = setting(10, "epochs between checkpoints (the last epoch is always saved)")
    torch_threads: int = setting(1, "torch intra-op threads per process")
    dist_update: str = setting("learner", "with --nproc > 1: learner (rank 0 updates on every rank's samples, "
                               "minibatch_size global; no collective per minibatch) or allreduce (every rank "
                               "updates on its own, minibatch_size per rank, one all-reduce per minibatch); "
                               "docs/speed.md", choices=DIST_UPDATES)
    solver: str = setting("analytic", "backend solving the update's convex subproblem (CPO: analytic, clarabel, "
                          "cvxpy; PCPO: also osqp, qpsolvers)", choices=_backends, metavar="BACKEND")
    verify_solver: str = setting("", "also solve each subproblem with this reference backend and log the "
                                 "largest step disagreement (solver_disagreement)", choices=_backends,
                                 metavar="BACKEND", default_text="off")
    verify_tolerance: float = setting(1e-6, "relative step disagreement with --verify-solver above which a "
                                      "warning is printed")
    solver_fallback: str = setting("analytic", "backend tried when --solver fails; '' skips the update instead",
                                   choices=lambda: ("", *_backends()), metavar="BACKEND")
    tensorboard: bool = setting(True, "also write TensorBoard scalars to RUN_DIR/tensorboard")
    progress_bar: bool = setting(True, "show a progress bar with the latest return and cost")
    safety_layer: bool = setting(False, "project every sampled action onto the one-step linearised state-wise "
                                 "constraints before the env sees it (Dalal et al. 2018, docs/safety_layer.md); "
                                 "needs a task reporting info['constraint_values']")
    safety_pretrain_steps: int = setting(20_000, "safety layer: random-action env steps its constraint models are "
                                         "fitted on before training")
    safety_fit_epochs: int = setting(20, "safety layer: Adam passes over the pre-training transitions")
    safety_hidden: tuple[int, ...] = setting((32, 32), "safety layer: hidden layer sizes of each constraint's "
                                             "model g_i(s), comma-separated", metavar="N,N,...")
    safety_margin: float = setting(0.01, "safety layer: slack asked of each linearised constraint, "
                                   "c_i(s) + g_i(s)'a <= -margin, in constraint units (>= 0)")
    safety_backend: str = setting("analytic", "safety layer: backend of the per-step action projection",
                                  choices=_action_backends)
    safety_log: bool = setting(False, "safety layer: also put each step's action shift, number of active "
                               "constraints and projection status into the step's info")

    def validate(self) -> None:
        """Refuse bad values early, naming the bad value and the valid ones. The algorithm name is the
        registry's to check (:func:`cmdp.algorithms.check_configs` validates both configs of a run)."""
        from cmdp.envs import check_task

        check_task(self.task)
        if self.cost_form not in COST_FORMS:
            raise choice_error("cost form", self.cost_form, COST_FORMS)
        if self.cost_discount not in COST_DISCOUNTS:
            raise choice_error("cost discount", self.cost_discount, COST_DISCOUNTS)
        if self.vector_mode not in VECTOR_MODES:
            raise choice_error("vector mode", self.vector_mode, VECTOR_MODES)
        if self.dist_update not in DIST_UPDATES:
            raise choice_error("dist_update", self.dist_update, DIST_UPDATES)
        _require(self.total_steps > 0, "total_steps", self.total_steps, "a positive integer")
        _require(self.num_envs > 0, "num_envs", self.num_envs, "a positive integer")
        _require(self.steps_per_epoch >= self.num_envs, "steps_per_epoch", self.steps_per_epoch,
                 f"an integer >= num_envs ({self.num_envs})")
        keys = self.cost_key_list()
        _require(len(keys) > 0 and all(keys) and len(set(keys)) == len(keys), "cost_keys", self.cost_keys,
                 "distinct info keys, comma-separated, e.g. cost or cost_hazards,cost_vases_contact")
        limits = self.cost_limit if isinstance(self.cost_limit, tuple) else (self.cost_limit,)
        _require(len(limits) in (1, len(keys)), "cost_limit", self.cost_limit,
                 f"one limit, or one per cost key ({len(keys)}: {', '.join(keys)})")
        _require(all(math.isfinite(d) and d >= 0 for d in limits), "cost_limit", self.cost_limit,
                 "finite numbers >= 0")
        from cmdp.user_task import parse_kwargs

        parse_kwargs(self.task_kwargs)
        _require(0 < self.gamma <= 1, "gamma", self.gamma, "a number in (0, 1]")
        for name in ("lam", "lam_c"):
            _require(0 <= getattr(self, name) <= 1, name, getattr(self, name), "a number in [0, 1]")
        _require(self.checkpoint_every > 0, "checkpoint_every", self.checkpoint_every, "a positive integer")
        _require(all(h > 0 for h in self.hidden), "hidden", self.hidden,
                 "positive layer sizes, e.g. 64,64")
        _require(self.safety_pretrain_steps >= 2, "safety_pretrain_steps", self.safety_pretrain_steps,
                 "an integer >= 2")
        _require(self.safety_fit_epochs > 0, "safety_fit_epochs", self.safety_fit_epochs, "a positive integer")
        _require(len(self.safety_hidden) > 0 and all(h > 0 for h in self.safety_hidden), "safety_hidden",
                 self.safety_hidden, "positive layer sizes, e.g. 32,32")
        _require(math.isfinite(self.safety_margin) and self.safety_margin >= 0, "safety_margin", self.safety_margin,
                 "a finite number >= 0")
        if self.safety_backend not in _action_backends():
            raise choice_error("safety layer backend", self.safety_backend, list(_action_backends()))
        if not self.safety_layer:  # a safety setting without the layer would be silently ignored
            def plain(v: Any) -> Any:
                return tuple(v) if isinstance(v, list) else v

            changed = [f.name for f in dataclasses.fields(self) if f.name.startswith("safety_")
                       and f.name != "safety_layer" and plain(getattr(self, f.name)) != plain(field_default(f))]
            if changed:
                flags = ", ".join("--" + name.replace("_", "-") for name in changed)
                raise BadInputError(f"bad settings {flags}: they configure the safety layer, which is off; "
                                    "valid: add --safety-layer, or leave them out")
        from cmdp.policies.networks import ACTIVATIONS

        if self.activation not in ACTIVATIONS:
            raise choice_error("activation", self.activation, list(ACTIVATIONS))

    def cost_key_list(self) -> tuple[str, ...]:
        """The constraint cost keys, in order (``cost_keys`` split at commas)."""
        return tuple(k.strip() for k in self.cost_keys.split(","))

    def cost_limits(self) -> tuple[float, ...]:
        """One limit per cost key (a single ``cost_limit`` applies to every key)."""
        limits = self.cost_limit if isinstance(self.cost_limit, tuple) else (self.cost_limit,)
        return tuple(float(d) for d in limits) * (len(self.cost_key_list()) if len(limits) == 1 else 1)

    @property
    def n_costs(self) -> int:
        """m, the number of constraints (cost keys)."""
        return len(self.cost_key_list())

    def env_kwargs(self) -> dict[str, Any]:
        """``task_kwargs`` as a dict."""
        from cmdp.user_task import parse_kwargs

        return parse_kwargs(self.task_kwargs)

    def run_dir(self) -> Path:
        return Path(self.out or f"runs/{self.algo}-{self.task}-seed{self.seed}")


def _require(ok: bool, name: str, value: object, valid: str) -> None:
    if not ok:
        raise BadInputError(f"bad value for {name}: {value!r}; valid: {valid}")


def check_positive(config: object, *names: str) -> None:
    """Refuse non-positive values of the named fields of an algorithm config."""
    for name in names:
        value = getattr(config, name)
        _require(value > 0, name, value, "a positive number")


# ---------------------------------------------------------------------------------------------------------
# dataclass <-> flags and files


def parse_int(text: str) -> int:
    """An integer, also written as 2e5 or 200_000."""
    try:
        value = float(text.replace("_", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid integer {text!r}; valid: an integer such as 20000 or 2e5") from None
    if not value.is_integer():
        raise argparse.ArgumentTypeError(f"invalid integer {text!r}; valid: an integer such as 20000 or 2e5")
    return int(value)


def parse_int_tuple(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"invalid layer sizes {text!r}; valid: comma-separated integers, e.g. 64,64") from None


def parse_limits(text: str) -> float | tuple[float, ...]:
    """One number (``25``), or several comma-separated (``25,10``: a tuple)."""
    try:
        values = tuple(float(v) for v in str(text).split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"invalid limits {text!r}; valid: a number or comma-separated numbers, e.g. 25 or 25,10") from None
    if not values:
        raise argparse.ArgumentTypeError(f"invalid limits {text!r}; valid: a number, e.g. 25, or 25,10")
    return values[0] if len(values) == 1 else values


LIMITS = float | tuple[float, ...]


def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def field_help(f: dataclasses.Field) -> str:
    """The one-line description :func:`setting` stored in a field ("" when it has none)."""
    return str(f.metadata.get("help") or "")


def field_choices(f: dataclasses.Field) -> tuple[str, ...] | None:
    """The valid values :func:`setting` stored in a field (None when any value of its type goes)."""
    choices = f.metadata.get("choices")
    if callable(choices):
        choices = choices()
    return tuple(choices) if choices is not None else None


def field_default(f: dataclasses.Field[Any]) -> Any:
    """The value a dataclass field takes when none is given: its default, or a fresh one from its factory."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise TypeError(f"field {f.name!r} has no default")


def _default_text(f: dataclasses.Field[Any]) -> str:
    if f.metadata.get("default_text"):
        return str(f.metadata["default_text"])
    default = field_default(f)
    if isinstance(default, tuple):
        return ",".join(str(v) for v in default)
    return repr(default) if default == "" else str(default)


def add_dataclass_flags(parser: argparse.ArgumentParser, cls: type, skip: tuple[str, ...] = (),
                        only: tuple[str, ...] | None = None, title: str | None = None,
                        description: str | None = None, choices: dict[str, Sequence[str] | None] | None = None,
                        ) -> None:
    """One flag per field (``--steps-per-epoch``) in an argument group ``title`` (default: the class name),
    with the field's description, valid values (``choices`` overrides a field's own; None: any value) and
    default. Flags default to 'not given' so files and saved configs can supply the value when absent."""
    group = parser.add_argument_group(title or cls.__name__, description)
    types = _field_types(cls)
    for f in dataclasses.fields(cls):
        if f.name in skip or (only is not None and f.name not in only):
            continue
        kind = types[f.name]
        valid = choices[f.name] if choices and f.name in choices else field_choices(f)
        valid = tuple(valid) if valid is not None else None
        text = field_help(f).replace("%", "%%")  # argparse %-formats help strings
        options: dict[str, Any] = {"default": argparse.SUPPRESS}
        if f.metadata.get("metavar"):
            options["metavar"] = f.metadata["metavar"]
            if valid is not None:  # the placeholder hides the valid values: list them
                text += f"; one of: {', '.join(repr(v) if v == '' else v for v in valid)}"
        options["help"] = f"{text} (default: {_default_text(f)})"
        flag = "--" + f.name.replace("_", "-")
        if kind is bool:
            group.add_argument(flag, action=argparse.BooleanOptionalAction, **options)
            continue
        parsers: dict[Any, Callable[[str], Any]] = {int: parse_int, float: float}
        parse = parsers.get(kind, parse_int_tuple if kind == tuple[int, ...] else str)
        if kind == LIMITS:
            parse = parse_limits
        group.add_argument(flag, type=parse, choices=valid, **options)


def current_keys(cls: type, values: dict[str, Any]) -> dict[str, Any]:
    """``values`` with the keys a config class renamed (its ``RENAMED_SETTINGS``, old name -> new name) under
    their new names, so configs saved before a rename still load."""
    renamed = getattr(cls, "RENAMED_SETTINGS", {})
    return {renamed.get(key, key): value for key, value in values.items()}


def build(cls: type, *layers: dict[str, Any]) -> Any:
    """Instantiate ``cls`` from its defaults overridden by each layer in turn (later layers win). Unknown keys
    are refused, naming the valid ones (old names of renamed settings are read as the new ones); values are
    coerced to the field types."""
    names = {f.name for f in dataclasses.fields(cls)}
    types = _field_types(cls)
    values: dict[str, Any] = {}
    for layer in layers:
        for key, value in current_keys(cls, layer).items():
            if key not in names:
                raise choice_error(f"{cls.__name__} setting", key, sorted(names))
            values[key] = _coerce(key, value, types[key])
    return cls(**values)


def _coerce(name: str, value: Any, kind: Any) -> Any:
    try:
        if kind is bool:
            if isinstance(value, str):
                if value.lower() not in ("true", "false", "1", "0"):
                    raise ValueError
                return value.lower() in ("true", "1")
            return bool(value)
        if kind is int:
            return parse_int(str(value)) if not isinstance(value, int) else value
        if kind is float:
            return float(value)
        if kind == tuple[int, ...]:
            return parse_int_tuple(value) if isinstance(value, str) else tuple(int(v) for v in value)
        if kind == LIMITS:
            if isinstance(value, (list, tuple)):
                values = tuple(float(v) for v in value)
                return values[0] if len(values) == 1 else values
            return parse_limits(value) if isinstance(value, str) else float(value)
        if isinstance(value, dict):  # task_kwargs given as a table in a config file
            return json.dumps(value)
        return value if isinstance(value, str) else str(value)
    except (ValueError, TypeError, argparse.ArgumentTypeError):
        kind_name = getattr(kind, "__name__", kind)
        raise BadInputError(f"bad value for {name}: {value!r}; valid: a value of type {kind_name}") from None


def load_config_file(path: str | Path) -> dict[str, Any]:
    """Read a JSON or TOML config file: top-level keys are TrainConfig fields; the ``algo_config`` table holds
    the algorithm's own settings (as in a saved ``config.json``)."""
    path = Path(path)
    if not path.exists():
        raise BadInputError(f"config file {str(path)!r} does not exist")
    text = path.read_text()
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except (ValueError, tomllib.TOMLDecodeError) as err:
        raise BadInputError(f"config file {str(path)!r} is not valid {path.suffix[1:] or 'JSON'}: {err}") from None
    return data


def to_dict(config: object) -> dict[str, Any]:
    """A config dataclass instance as JSON-ready values (tuples as lists)."""
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise TypeError(f"to_dict needs a dataclass instance, got {config!r}")
    out = dataclasses.asdict(config)
    return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}


def save_run_config(path: Path, train: TrainConfig, algo: object) -> None:
    data = {**to_dict(train), "algo_config": to_dict(algo)}
    path.write_text(json.dumps(data, indent=2) + "\n")


def split_config(data: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split a loaded file into (TrainConfig values, algorithm values)."""
    data = dict(data)
    return data, dict(data.pop("algo_config", {}))


__all__ = [
    "COST_DISCOUNTS", "COST_FORMS", "TrainConfig", "add_dataclass_flags", "build", "check_positive", "load_config_file",
    "parse_int", "save_run_config", "split_config", "to_dict",
]
