"""The model registry: trained PackMan Q-networks, verified and loaded once at start.

Layout (written by training/, read here):

    models/registry.json                {"default": "<id>", "models": ["<id>", ...]}
    models/<id>/model.onnx              the Q-network, <id> = "<name>-<version>", e.g. "packman-v1"
    models/<id>/manifest.json           {"name", "version", "created", "file": "model.onnx",
                                         "sha256": "<hex of the file>", ...training metadata}

Each listed model gets one ONNX Runtime session (CPU provider, thread counts set explicitly),
created at start. A model whose file is missing, whose sha256 does not match its manifest, that
ONNX Runtime cannot load, or whose inputs are not PackMan's features (features.py: the manifest's
"features" set and "candidates" policy, features.manifest_contract) is refused:
a log line says why, `statuses()` reports it (for /readyz and /v1/policies), and asking for it
raises ModelUnavailable. Nothing here raises at load time, so the heuristics keep serving
whatever the models folder holds.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from service.engine import InvalidInput

from .features import ModelMismatch, check_session_inputs, manifest_contract

log = logging.getLogger("service.models")

DEFAULT_MODELS_DIR = Path(__file__).resolve().parents[2] / "models"


class ModelUnavailable(InvalidInput):
    """The requested model version is unknown or was refused at load time."""


@dataclass
class ModelStatus:
    id: str
    ok: bool
    error: str | None = None
    sha256: str | None = None
    manifest: dict[str, Any] = field(default_factory=dict)

    def public(self) -> dict[str, Any]:
        """What /v1/policies and /readyz show of a model."""
        return {
            "id": self.id,
            "ok": self.ok,
            "error": self.error,
            "sha256": self.sha256,
            "version": self.manifest.get("version"),
            "created": self.manifest.get("created"),
        }


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def open_session(path: Path, threads: int = 1) -> Any:
    """An ONNX Runtime session on the CPU provider with explicit thread counts (intra-op `threads`,
    inter-op 1): the one way this project opens a model, for serving and for export's parity checks."""
    import onnxruntime as ort  # here, not at the top: a service without models never loads it

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), sess_options=options, providers=["CPUExecutionProvider"])


class ModelRegistry:
    def __init__(
        self, models_dir: Path, default: str | None, statuses: dict[str, ModelStatus], sessions: dict[str, Any]
    ):
        self.models_dir = models_dir
        self.default = default
        self._statuses = statuses
        self._sessions = sessions

    @classmethod
    def load(cls, models_dir: Path | None = None, threads: int = 1) -> ModelRegistry:
        """Verify and load every model listed in registry.json. Never raises for a bad model."""
        models_dir = Path(models_dir or DEFAULT_MODELS_DIR)
        registry_path = models_dir / "registry.json"
        statuses: dict[str, ModelStatus] = {}
        sessions: dict[str, Any] = {}
        if not registry_path.exists():
            log.warning("no model registry at %s: policy 'packman' is unavailable", registry_path)
            return cls(models_dir, None, statuses, sessions)
        try:
            registry = json.loads(registry_path.read_text())
            ids = [str(m) for m in registry.get("models", [])]
            default = registry.get("default")
        except (OSError, ValueError, AttributeError) as exc:
            log.error("model registry %s is unreadable: %s", registry_path, exc)
            return cls(models_dir, None, statuses, sessions)
        for model_id in ids:
            status, session = cls._load_one(models_dir / model_id, model_id, threads)
            statuses[model_id] = status
            if session is not None:
                sessions[model_id] = session
                log.info("model %s loaded (sha256 %s)", model_id, status.sha256)
            else:
                log.error("model %s refused: %s", model_id, status.error)
        return cls(models_dir, default if isinstance(default, str) else None, statuses, sessions)

    @staticmethod
    def _load_one(folder: Path, model_id: str, threads: int) -> tuple[ModelStatus, Any]:
        try:
            manifest = json.loads((folder / "manifest.json").read_text())
        except (OSError, ValueError) as exc:
            return ModelStatus(model_id, False, f"manifest unreadable: {exc}"), None
        model_path = folder / str(manifest.get("file", "model.onnx"))
        if not model_path.is_file():
            return ModelStatus(model_id, False, f"model file {model_path.name} missing", manifest=manifest), None
        actual = sha256_of(model_path)
        if actual != manifest.get("sha256"):
            error = f"sha256 mismatch: file has {actual}, manifest says {manifest.get('sha256')}"
            return ModelStatus(model_id, False, error, actual, manifest), None
        try:
            session = open_session(model_path, threads)
        except Exception as exc:  # onnxruntime raises its own exception types for bad files
            return ModelStatus(model_id, False, f"ONNX Runtime cannot load it: {exc}", actual, manifest), None
        try:
            feature_set, _ = manifest_contract(manifest)
            check_session_inputs(session, feature_set)
        except ModelMismatch as exc:
            error = f"inputs do not match the served features: {exc}"
            return ModelStatus(model_id, False, error, actual, manifest), None
        return ModelStatus(model_id, True, None, actual, manifest), session

    # -- reading -----------------------------------------------------------------------------------

    def statuses(self) -> list[ModelStatus]:
        return list(self._statuses.values())

    @property
    def ready(self) -> bool:
        """True when every listed model loaded (a refused model makes /readyz report it)."""
        return all(s.ok for s in self._statuses.values())

    def resolve(self, model_id: str | None) -> str:
        """The model id a shipment uses: its own, or the registry default. Raises ModelUnavailable."""
        chosen = model_id or self.default
        if chosen is None:
            raise ModelUnavailable("no PackMan model is registered: policy 'packman' is unavailable")
        status = self._statuses.get(chosen)
        if status is None:
            raise ModelUnavailable(f"unknown model {chosen!r}; registered: {sorted(self._statuses)}")
        if not status.ok:
            raise ModelUnavailable(f"model {chosen!r} was refused at load time: {status.error}")
        return chosen

    def session(self, model_id: str) -> Any:
        return self._sessions[self.resolve(model_id)]

    def manifest(self, model_id: str) -> dict[str, Any]:
        return self._statuses[self.resolve(model_id)].manifest
