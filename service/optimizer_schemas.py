"""The request's `optimizer` object, derived from the optimizer registry (`demcal.optimizers.OPTIMIZERS`).

One model per method: the common settings (`OptimizerIn`) plus the fields of the method's own settings type, with
their defaults, constraints and docstrings. The request's `method` picks the model (absent: `DEFAULT_METHOD`, so
that today's requests keep their meaning). A 422 names an unknown method and the known ones, and a field that is
another method's setting together with that method; any other unknown field is refused by name ("Extra inputs").
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING, Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, WrapValidator, create_model

from demcal.optimizer import MethodSettings, OptimizerSettings
from demcal.optimizers import DEFAULT_METHOD, OPTIMIZERS, methods_with_setting, optimizer_method

_COMMON = OptimizerSettings()


class OptimizerIn(BaseModel):
    """The search method and the settings every method shares; each method's model adds its own settings."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    method: str
    seed: int = Field(_COMMON.seed, ge=0, le=2**32 - 1)
    target_r2: float = Field(_COMMON.target_r2, ge=0.0, description="stop once the best R2 is at or below it")
    max_evaluations: int | None = Field(
        None, ge=1, le=100_000, description="objective evaluations per run at most; default: the method's (GSA: "
        "2·D·max_chains + 1; the others: the thesis's GSA budget, 2·D·120 + 1)"
    )
    independent_runs: int = Field(
        1, ge=1, le=16, description="K independent runs, seeds seed, seed+1, …; they run concurrently "
        "within the worker's process budget and the result gives each run's best and mean ± std per parameter",
    )
    random_starts: bool = Field(
        False, description="start each run at a random point of the bounds (drawn from its seed) instead of `start`"
    )
    stop_within_noise_chains: int | None = Field(
        None, ge=1, le=10_000, description="stop a run once its best R2 has improved by no more than the expected "
        "floor (the noise: needs sample.replicates ≥ 2 or two specimens at one σ3) over this many Markov chains; "
        "null never stops for it",
    )
    early_stopping: bool = Field(
        _COMMON.early_stopping, description="stop an evaluation's simulations as soon as their curves so far prove "
        "that GSA will reject it and that it cannot be a new best (a certain lower bound of its R2, not an estimate): "
        "the search proposes, accepts and finds exactly what it would without, at less cost. With one packing "
        "(sample.replicates = 1) and GSA; ignored otherwise",
    )

    def method_settings(self) -> MethodSettings:
        """The method's own settings, as its registry entry's type."""
        settings = optimizer_method(self.method).settings
        return settings(**{name: getattr(self, name) for name in settings.requested_fields()})

    def max_evaluations_per_run(self, dimensions: int) -> int:
        """The request's limit, or the method's default for `dimensions` free parameters."""
        return self.max_evaluations or self.method_settings().default_max_evaluations(dimensions)

    def to_stored(self, dimensions: int) -> dict:
        """The stored form (storage/stored_requests.py): the common settings with the evaluation limit made
        explicit, and every stored setting of the method (those a request may not set at their defaults)."""
        own = self.method_settings()
        return {**self.model_dump(mode="json", include=set(OptimizerIn.model_fields)),
                "max_evaluations": self.max_evaluations_per_run(dimensions),
                **own.model_dump(mode="json", include=set(type(own).stored_fields()))}


def _request_model(name: str) -> type[OptimizerIn]:
    method = OPTIMIZERS[name]
    own = method.settings.requested_fields()
    fields: dict[str, Any] = {"method": (Literal[name], Field(name if name == DEFAULT_METHOD else ...,
                                                              description=f"{name}: {method.summary}"))}
    # Each own setting as its settings type declares it: type, default, limits, description.
    fields.update({field: (method.settings.model_fields[field].annotation,
                           copy.copy(method.settings.model_fields[field])) for field in own})
    return create_model(f"{name.upper()}OptimizerIn", __base__=OptimizerIn,
                        __doc__=f"{name}: {method.summary}. Its own settings: {', '.join(own) or 'none'}.", **fields)


REQUEST_MODELS: dict[str, type[OptimizerIn]] = {name: _request_model(name) for name in OPTIMIZERS}
"""Method → the model of an `optimizer` object that names it."""


def _validate_optimizer(value: Any, _handler: Any) -> OptimizerIn:
    """The model of the method the object names; refuses, by name, an unknown method and a setting that is another
    method's. Errors inside the method's model keep their plain location (`optimizer.visiting_q`)."""
    if isinstance(value, OptimizerIn):
        return value
    if not isinstance(value, dict):  # the default method's model says what is expected
        return REQUEST_MODELS[DEFAULT_METHOD].model_validate(value)
    name = value.get("method", DEFAULT_METHOD)
    if not isinstance(name, str):
        raise ValueError(f"method must be one of: {', '.join(OPTIMIZERS)}")
    method = optimizer_method(name)
    own = set(OptimizerIn.model_fields) | set(method.settings.requested_fields())
    problems = [f"{field} is a setting of {' and '.join(others)}, not of {name}"
                for field in value if field not in own and (others := methods_with_setting(field))]
    if problems:
        raise ValueError(f"{'; '.join(problems)} (the settings of {name} beyond the common ones: "
                         f"{', '.join(method.settings.requested_fields()) or 'none'})")
    return REQUEST_MODELS[name].model_validate(value)


if TYPE_CHECKING:
    AnyOptimizerIn = OptimizerIn
else:
    AnyOptimizerIn = Annotated[
        Union[tuple(REQUEST_MODELS.values())], WrapValidator(_validate_optimizer)]
    """The type of a request's `optimizer` field: its schema is any method's model, and `method` picks the one."""


def optimizer_methods() -> dict[str, dict]:
    """Each method's summary and its own settings (beyond the common ones) at their defaults, for clients."""
    return {name: {"summary": method.summary, "settings": method.settings().model_dump(
                       mode="json", include=set(method.settings.requested_fields()))}
            for name, method in OPTIMIZERS.items()}


def default_optimizer() -> OptimizerIn:
    """The `optimizer` object of a request that gives none: the default method at its defaults."""
    return REQUEST_MODELS[DEFAULT_METHOD].model_validate({})
