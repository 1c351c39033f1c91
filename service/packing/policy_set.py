"""The policies a shipment may name, as served: one instance per heuristic (and forecast), one PackMan per model
(following forecast's plan where its gate admits the flow, as the default policy does)."""

from __future__ import annotations

import threading

from service.engine import InvalidInput
from service.planning.forecast import Forecast
from service.policies import FORECAST, HEURISTICS, PACKMAN, POLICY_NAMES, Policy, make_policy
from service.policies.models import ModelRegistry, ModelUnavailable
from service.policies.packman import PackMan

from .errors import InvalidRequest, ModelNotServable


class PolicySet:
    def __init__(self, registry: ModelRegistry):
        self.registry = registry
        self._heuristics: dict[str, Policy] = {name: make_policy(name) for name in HEURISTICS}
        self._heuristics[FORECAST] = Forecast()
        self._packman: dict[str, Policy] = {}
        self._packman_lock = threading.Lock()

    def resolve_model(self, policy: str, model: str | None) -> str | None:
        """The model id a new shipment pins (packman only); it is checked to serve now, not at the first box."""
        if policy != PACKMAN:
            if model is not None:
                raise InvalidRequest(f"model applies only to policy {PACKMAN!r}, not {policy!r}")
            return None
        try:
            model_id = self.registry.resolve(model)
            self._serving(PACKMAN, model_id)
        except ModelUnavailable as exc:
            raise ModelNotServable(str(exc)) from None
        return model_id

    def get(self, name: str, model_id: str | None) -> Policy:
        """The policy serving a shipment of policy `name` (and pinned model)."""
        try:
            return self._serving(name, model_id)
        except ModelUnavailable as exc:
            raise ModelNotServable(str(exc)) from None

    def statuses(self) -> list[tuple[str, bool, str | None]]:
        """(name, available, why not) for every policy name, in POLICY_NAMES order."""
        out: list[tuple[str, bool, str | None]] = []
        for name in POLICY_NAMES:
            if name != PACKMAN:
                out.append((name, True, None))
                continue
            try:
                self._serving(PACKMAN, self.registry.resolve(None))
                out.append((name, True, None))
            except ModelUnavailable as exc:
                out.append((name, False, str(exc)))
        return out

    def _serving(self, name: str, model_id: str | None) -> Policy:
        if name != PACKMAN:
            return self._heuristics[name]
        assert model_id is not None
        with self._packman_lock:
            policy = self._packman.get(model_id)
            if policy is None:
                try:
                    # the model decides what a plan for the rest of the flow does not (forecast's gate
                    # alone: elsewhere every decision is the model's)
                    policy = Forecast(PackMan(self.registry, model_id), name=PACKMAN)
                except InvalidInput as exc:  # ModelUnavailable from the registry
                    raise ModelUnavailable(str(exc)) from None
                except (ValueError, KeyError, RuntimeError) as exc:
                    # a session whose inputs do not match what PackMan feeds it
                    raise ModelUnavailable(f"model {model_id!r} cannot serve: {exc}") from None
                self._packman[model_id] = policy
            return policy
