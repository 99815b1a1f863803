"""Names with one meaning each: the old second meanings (surrogates' ``evaluate``, the velocity tasks'
``COST_FORMS``) still import, with a DeprecationWarning naming the new name, and nothing else answers."""

from __future__ import annotations

import pytest

from cmdp.config import COST_FORMS
from cmdp.surrogates import objectives
from tasks import velocity


def test_old_names_import_with_a_deprecation_warning():
    """Catches an alias removed (user code importing the old name breaks) or silently kept (nobody learns of
    the rename), and an alias bound to the wrong object (velocity's COST_FORMS is not the run's cost form)."""
    with pytest.warns(DeprecationWarning, match="use surrogate_values"):
        from cmdp.surrogates.objectives import evaluate
    assert evaluate is objectives.surrogate_values
    with pytest.warns(DeprecationWarning, match="use VELOCITY_COSTS"):
        from tasks.velocity import COST_FORMS as velocity_forms
    assert velocity_forms == velocity.VELOCITY_COSTS == ("indicator", "speed")
    assert set(velocity_forms).isdisjoint(COST_FORMS)
    with pytest.warns(DeprecationWarning, match="use VelocityForm"):
        assert velocity.CostForm is velocity.VelocityForm


def test_unknown_names_are_still_attribute_errors():
    """The module-level __getattr__ must not swallow every missing name (hasattr would then lie)."""
    with pytest.raises(AttributeError, match="has no attribute 'evaluate_run'"):
        objectives.evaluate_run  # noqa: B018
    assert not hasattr(velocity, "COST_FORM")
