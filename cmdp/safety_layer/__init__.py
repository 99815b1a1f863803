r"""A safety layer (Dalal et al. 2018, "Safe Exploration in Continuous Action Spaces"): before the env sees an
action, project it onto the one-step linearised state-wise constraints,

    a' = argmin_x 1/2 |x - a|^2   s.t.   c_i(s) + g_i(s)'x <= -margin  (i = 1..M),   x in the action box,

with g_i fitted before training on random-action transitions (:mod:`cmdp.safety_layer.pretrain`,
:class:`ConstraintModel`) and the projection solved exactly for any number of active constraints by
:func:`cmdp.solvers.solve_action_projection` (Dalal's closed form assumes at most one is active).

Why the policy gradient stays unbiased
--------------------------------------
The layer is part of the environment (:class:`SafetyLayer` is a gymnasium wrapper). From the learner's side
the wrapped env is an ordinary MDP whose transition kernel is P'(s' | s, a) = P(s' | s, a'(s, a)) with the
deterministic map a -> a'(s, a) (the model is fixed during training), and whose reward and cost are those of
the projected step. The learner samples a ~ pi(.|s), stores log pi(a|s) of that SAMPLED action, and the
wrapped env returns the reward of (s, a'(s, a)). The likelihood-ratio identity
grad J = E[sum_t grad log pi(a_t|s_t) A(s_t, a_t)] needs nothing of the kernel but that it does not depend on
the policy parameters, which P' satisfies; so every estimator (PPO's clipped ratio, the TRPO/CPO surrogates,
GAE) is the same estimator of the same kind of gradient, now of the wrapped MDP's return, and every algorithm
runs unchanged.

What it changes: the learner optimises the wrapped MDP (not the original one): its optimum is the best policy
among those composed with the projection; the actions that hit the real env are the projected a', not the
sampled a (so a' is what a rollout's cost and reward reflect, and the stored log-probability is of a); and
the policy gets no gradient from the part of a that the projection removed (many sampled actions map to one
a'), so it need not learn to stay safe on its own: evaluation and rendering wrap the env in the same layer
(saved with the run). The per-step cost is a solve of a k-dimensional QP with M rows (docs/safety_layer.md
has the timing). See docs/safety_layer.md for the tasks and the measured effect.
"""

from cmdp.safety_layer.model import ConstraintModel
from cmdp.safety_layer.pretrain import FitReport, Transitions, collect_transitions, fit_constraint_model
from cmdp.safety_layer.run import load_model, save_model, training_wrapper, wrap_for_run
from cmdp.safety_layer.wrapper import CONSTRAINT_KEY, SafetyLayer

__all__ = [
    "CONSTRAINT_KEY",
    "ConstraintModel",
    "FitReport",
    "SafetyLayer",
    "Transitions",
    "collect_transitions",
    "fit_constraint_model",
    "load_model",
    "save_model",
    "training_wrapper",
    "wrap_for_run",
]
