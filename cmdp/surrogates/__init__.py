"""torch rollouts -> solver inputs: g, b, c, Fisher-vector products, the explicit Fisher for small networks,
the mean KL, and the predicted-against-actual bookkeeping of each step.

Units: g and b are gradients of per-step surrogates; c = (J_c - d) / T is in the same units (see
:mod:`cmdp.surrogates.units`).
"""

from cmdp.surrogates.bookkeeping import (
    NO_PREDICTION,
    NOT_MEASURED,
    StepPrediction,
    UpdateRecord,
    constraint_metrics,
    predict,
)
from cmdp.surrogates.builder import (
    NaturalDirections,
    SurrogateData,
    build_surrogates,
    cpo_problem,
    dense_fisher,
    fisher_rows,
    natural_directions,
    pcpo_problem,
    surrogate_gradients,
)
from cmdp.surrogates.fisher import FisherVectorProduct, explicit_fisher
from cmdp.surrogates.flat import flat_grad, get_flat, set_flat, trainable
from cmdp.surrogates.objectives import SurrogateValues, kl_to_old, surrogate, surrogate_values
from cmdp.surrogates.units import ConstraintValue, constraint_value

__all__ = [
    "NOT_MEASURED", "NO_PREDICTION", "ConstraintValue", "FisherVectorProduct", "NaturalDirections",
    "StepPrediction", "SurrogateData", "SurrogateValues", "UpdateRecord", "build_surrogates",
    "constraint_metrics", "constraint_value", "cpo_problem", "dense_fisher", "explicit_fisher",
    "fisher_rows", "flat_grad", "get_flat", "kl_to_old", "natural_directions", "pcpo_problem", "predict",
    "set_flat", "surrogate", "surrogate_gradients", "surrogate_values", "trainable",
]
