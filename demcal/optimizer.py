"""The seam between the calibration loop and a search method: ask for a point, tell its R2 (the objective's value).

In the style of Optuna's ask-and-tell interface. The loop (`demcal.calibration`)
knows a search method only through `Optimizer`; GSA (`demcal.annealing`) and
TPE (`demcal.tpe`) implement it. Both are deterministic for a seed, so an
interrupted calibration rebuilds its optimizer by replay: told the stored
values in order, it asks the same points again. `OptimizerSettings` holds what
every method shares and the method's own settings (a `MethodSettings` of the
type `demcal.optimizers` registers with it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, ClassVar, Generator, Mapping, Protocol, Sequence, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict

from demcal.statuses import EvaluationStatus
from demcal.surrogate import Observation

_Settings = TypeVar("_Settings", bound="MethodSettings")


THESIS_MAX_CHAINS = 120
"""The thesis's GSA budget in Markov chains (section 4.1): 2·D evaluations each."""


class MethodSettings(BaseModel):
    """The base of a method's own settings (GSA's temperatures, TPE's none yet): one frozen model per method,
    registered with it in `demcal.optimizers`, from which the API's `optimizer` object, the stored request and the
    CLI's choices derive. Each field has a default and a docstring (its description in the API); its constraints are
    what the API accepts. Unknown fields are refused."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, use_attribute_docstrings=True)

    stored_only: ClassVar[frozenset[str]] = frozenset()
    """Fields a request may not set but every stored job records, at the value it ran with, so that jobs stored
    before their value changed replay (GSA's `visiting_distribution`)."""
    unrequested: ClassVar[frozenset[str]] = frozenset()
    """Fields neither requested nor stored: every job runs at their default (studies and tests vary them)."""

    @classmethod
    def requested_fields(cls) -> list[str]:
        """The fields a request's `optimizer` object may set."""
        return [name for name in cls.model_fields if name not in cls.stored_only | cls.unrequested]

    @classmethod
    def stored_fields(cls) -> list[str]:
        """The fields a stored request records, every one of them required there."""
        return [name for name in cls.model_fields if name not in cls.unrequested]

    def default_max_evaluations(self, dimensions: int) -> int:
        """The evaluation limit per run of a request that gives none, for `dimensions` free parameters: the
        thesis's GSA budget, 2·D·120 + 1, unless the method says otherwise."""
        return 2 * dimensions * THESIS_MAX_CHAINS + 1

    def points_per_round(self) -> int:
        """The points one run evaluates at once (1 but for the bayesian method's rounds): for the cost estimate."""
        return 1

    def extra_point_packings(self, replicates: int) -> int:
        """Packings a run simulates beyond its points × `replicates` (the bayesian scatter points): for the cost
        estimate."""
        return 0

    def cheap_sample(self) -> tuple[float, int] | None:
        """(scale, points): a run's first points on the calibration's sample scaled down (the bayesian method's two
        fidelities), for the cost estimate; None: every point on the calibration's sample."""
        return None

    def sized_for(self, parallel_simulations: int, simulations_per_point: int) -> "MethodSettings":
        """These settings for an executor that runs `parallel_simulations` at once, an evaluation being
        `simulations_per_point` simulations: unchanged unless the method sizes itself by it (the bayesian
        method's round). Called once, at a job's first start; the worker records the result in the job's run."""
        return self


@dataclass(frozen=True)
class OptimizerSettings:
    """What every method shares, and the method's own settings.

    The defaults are the thesis's GSA (section 4.1)."""

    method: str = "gsa"
    """A name in `demcal.optimizers.OPTIMIZERS`."""
    seed: int = 419303
    target_r2: float = 2.0e-4
    """Stop once the best R2 is at or below it."""
    max_evaluations: int = 1000
    early_stopping: bool = True
    """Stop an evaluation's simulations once their curves prove that the method will certainly reject it and that
    it cannot be a new best (for methods that can say so: GSA); nothing but the cost changes."""
    method_settings: MethodSettings | None = None
    """The method's own settings, of the type its registry entry names; None: that type's defaults."""

    def own(self, kind: type[_Settings]) -> _Settings:
        """The method's own settings as `kind` (its defaults when none were given); a TypeError if they are another
        method's."""
        if self.method_settings is None:
            return kind()
        if not isinstance(self.method_settings, kind):
            raise TypeError(f"optimizer {self.method!r} takes {kind.__name__}, not "
                            f"{type(self.method_settings).__name__}")
        return self.method_settings


LOW_FIDELITY = "low_fidelity"
"""The optimizer field (1.0) of an evaluation on the cheap sample: stored with it, it keeps the evaluation out of
the best point and the R2 figures."""


def on_cheap_sample(optimizer_fields: Mapping[str, float] | None) -> bool:
    """Whether an evaluation with these optimizer fields (live or stored) ran on a two-fidelity search's cheap
    sample."""
    return bool((optimizer_fields or {}).get(LOW_FIDELITY))


@dataclass(frozen=True)
class Proposal:
    """A point the optimizer asks to evaluate, and where in its own search it is."""

    evaluation_index: int
    x: tuple[float, ...]
    fields: dict[str, float] = field(default_factory=dict)
    """The optimizer's own bookkeeping, stored with the evaluation: GSA's chain and temperature."""
    packings: tuple[int, ...] = ()
    """The model's packings for this point, by index (0: the sample's own; `demcal.executor.packing_indices`), where
    they are more than the sample's replicates; (): the sample's replicates. The bayesian method asks for a few
    points on several packings, each point on packings of its own besides the sample's, whose spread measures the
    scatter between specimens."""
    low_fidelity: bool = False
    """Simulate this point on the cheap sample (`BayesianSettings.low_fidelity_scale`), not the calibration's: it
    informs the surrogate and never competes for the best point."""

    def packings_of(self, replicates: int) -> int | tuple[int, ...]:
        """What this point runs on, for a sample of `replicates` packings: its own packings where they are more."""
        return self.packings if len(self.packings) > replicates else replicates


@dataclass(frozen=True)
class Acceptance:
    """A point the optimizer moved to: GSA's accepted moves; for other methods, each new best."""

    evaluation_index: int
    x: tuple[float, ...]
    r2: float
    fields: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class OptimizerResult:
    best_x: tuple[float, ...]
    best_r2: float
    evaluations: int
    stop_reason: str
    """'converged', 'max_evaluations', the method's own end ('max_chains') or the reason the loop stopped it."""


class Optimizer(Protocol):
    def ask(self) -> Proposal | None:
        """The next point to evaluate; None once the search has ended (`result().stop_reason` says why)."""

    def ask_round(self) -> list[Proposal]:
        """The points that may be evaluated at once (one for a sequential method); every one must be told before
        the next call. Empty once the search has ended."""

    def tell(self, proposal: Proposal, r2: float, status: EvaluationStatus = EvaluationStatus.SUCCEEDED,
             observation: Observation | None = None) -> Acceptance | None:
        """The R2 of a point asked (for STOPPED_EARLY, a lower bound of it; for FAILED, FAILED_EVALUATION_R2),
        and what the simulations showed (`demcal.surrogate.Observation`, for methods that model it); the accepted
        point, if the optimizer moved there."""

    def rejection_bound(self, proposal: Proposal) -> float | None:
        """An R2 at or above which the pending proposal is certainly neither accepted nor a new best, so
        that its simulations may stop once a lower bound reaches it; None when every value informs the search."""

    def stop(self, reason: str) -> None:
        """End the search from outside (cancel, shutdown, too many failures)."""

    def result(self) -> OptimizerResult: ...


class SequentialOptimizer:
    """What every method shares: one proposal at a time, the best so far, the target and the evaluation limit.

    A method writes `_search`, a generator that yields (x, fields) and is sent each value."""

    def __init__(self, bounds: Sequence[tuple[float, float]], settings: OptimizerSettings):
        self.lower = np.array([b[0] for b in bounds], dtype=float)
        self.upper = np.array([b[1] for b in bounds], dtype=float)
        if np.any(self.lower >= self.upper):
            raise ValueError("every lower bound must be below its upper bound")
        self.settings = settings
        self.evaluations = 0
        self.best_x: tuple[float, ...] | None = None
        self.best_r2 = math.inf
        self._stop_reason: str | None = None
        self._pending: Proposal | None = None
        self._accepted = False
        self._steps = self._search()
        self._next = self._advance(None)

    def _search(self) -> Generator[tuple[np.ndarray, dict], float, None]:
        raise NotImplementedError

    def _advance(self, value: float | None):
        try:
            return next(self._steps) if value is None else self._steps.send(value)
        except StopIteration:
            return None

    def ask(self) -> Proposal | None:
        if self._pending is not None:
            raise RuntimeError(f"evaluation {self._pending.evaluation_index} was asked and not told")
        if self._stop_reason is None and self.evaluations >= self.settings.max_evaluations:
            self._stop_reason = "max_evaluations"
        if self._stop_reason is None and self._next is None:
            self._stop_reason = self._natural_end
        if self._stop_reason is not None:
            return None
        x, fields = self._next
        self._pending = Proposal(self.evaluations, tuple(float(v) for v in x), dict(fields))
        return self._pending

    def ask_round(self) -> list[Proposal]:
        proposal = self.ask()
        return [] if proposal is None else [proposal]

    def tell(self, proposal: Proposal, r2: float, status: EvaluationStatus = EvaluationStatus.SUCCEEDED,
             observation: Observation | None = None) -> Acceptance | None:
        if self._pending is None or proposal.evaluation_index != self._pending.evaluation_index:
            raise RuntimeError(f"evaluation {proposal.evaluation_index} was not the one asked")
        self._pending = None
        self.evaluations += 1
        if r2 < self.best_r2:
            self.best_r2, self.best_x = float(r2), proposal.x
        if self.best_r2 <= self.settings.target_r2:
            self._stop_reason = "converged"
            return None
        self._accepted = False
        self._next = self._advance(float(r2))
        if not self._accepted:
            return None
        return Acceptance(proposal.evaluation_index, proposal.x, float(r2), proposal.fields)

    def rejection_bound(self, proposal: Proposal) -> float | None:
        return None

    def stop(self, reason: str) -> None:
        self._stop_reason = self._stop_reason or reason

    _natural_end = "search ended"

    def result(self) -> OptimizerResult:
        best_x = self.best_x if self.best_x is not None else tuple(float(v) for v in self.lower * np.nan)
        return OptimizerResult(best_x, float(self.best_r2), self.evaluations,
                               self._stop_reason or "not finished")


def minimize(
    optimizer: Optimizer,
    objective: Callable[[Proposal], float],
    on_accept: Callable[[Acceptance], None] = lambda point: None,
    should_stop: Callable[[], str | None] = lambda: None,
) -> OptimizerResult:
    """Ask, evaluate, tell, until the optimizer ends or `should_stop` (asked before every evaluation) says why."""
    while True:
        reason = should_stop()
        if reason:
            optimizer.stop(reason)
        proposal = None if reason else optimizer.ask()
        if proposal is None:
            return optimizer.result()
        accepted = optimizer.tell(proposal, objective(proposal))
        if accepted is not None:
            on_accept(accepted)
