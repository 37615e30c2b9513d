"""Checkpoint files of the learned allocators (``mrta-checkpoint/1``).

A checkpoint is one ``torch.save`` file holding only tensors and strings, read back with
``torch.load(weights_only=True)`` (no pickled code is ever executed)::

    {"format": "mrta-checkpoint/1",
     "meta": "<JSON>",          # model name, architecture, training metadata, resume state
     "tensors": {name: tensor}, # "model.*" weights; "optimizer.*", "rng.*" when resumable
     "digest": "<sha256>"}      # over meta and every tensor: a changed byte is detected

``meta`` holds ``model`` ("capam" / "bigcam"), ``arch`` (the network's hyperparameters),
``training`` (steps, seed, options, versions, warm-start report) and, in checkpoints written
during training, ``resume`` (counters, optimizer scalars, RNG and env states). Any problem
(missing, truncated, corrupt, tampered, not a checkpoint, another model, weights that do not fit
the architecture) is a ValueError that says which. Files are written atomically.

Shipped models are package data: ``mrta_plugins/<model>/models/<name>.pt``; the plugins
resolve ``checkpoint=None`` to the shipped ``default`` model.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import torch
from torch import nn

from mrta.files import atomic_write

FORMAT = "mrta-checkpoint/1"
MODELS = ("capam", "bigcam")
#: Largest checkpoint file read (bytes).
MAX_BYTES = 2 * 1024**3


@dataclass
class Checkpoint:
    """The content of a checkpoint file.

    Attributes:
        model: "capam" or "bigcam".
        arch: the network's constructor arguments.
        weights: the network's state_dict.
        training: training metadata (JSON-ready).
        resume: the resume state (JSON-ready), None in a model-only file.
        tensors: further tensors of the resume state (optimizer, RNG), by name.
    """

    model: str
    arch: dict[str, Any]
    weights: dict[str, torch.Tensor]
    training: dict[str, Any] = field(default_factory=dict)
    resume: dict[str, Any] | None = None
    tensors: dict[str, torch.Tensor] = field(default_factory=dict)


def _digest(meta: str, tensors: dict[str, torch.Tensor]) -> str:
    h = hashlib.sha256()
    h.update(FORMAT.encode())
    h.update(meta.encode())
    for name in sorted(tensors):
        t = tensors[name].detach().cpu().contiguous()
        h.update(f"\n{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def save_checkpoint(path: str | os.PathLike[str], checkpoint: Checkpoint) -> Path:
    """Write ``checkpoint`` to ``path`` atomically; returns the path."""
    if checkpoint.model not in MODELS:
        raise ValueError(f"model: {checkpoint.model!r} must be one of {', '.join(MODELS)}")
    tensors = {f"model.{k}": v.detach().cpu().clone() for k, v in checkpoint.weights.items()}
    for name, tensor in checkpoint.tensors.items():
        tensors[name] = tensor.detach().cpu().clone()
    meta = json.dumps(
        {
            "model": checkpoint.model,
            "arch": checkpoint.arch,
            "training": checkpoint.training,
            "resume": checkpoint.resume,
        },
        allow_nan=False,
        sort_keys=True,
    )
    payload = {"format": FORMAT, "meta": meta, "tensors": tensors, "digest": _digest(meta, tensors)}
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    data = buffer.getvalue()
    return atomic_write(path, lambda f: f.write(data), binary=True)


def load_checkpoint(path: str | os.PathLike[str], model: str | None = None) -> Checkpoint:
    """Read and verify a checkpoint (``model``: the model it must hold, if given)."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise ValueError(f"checkpoint {path}: cannot read ({exc.strerror})") from None
    if path.is_dir():
        raise ValueError(f"checkpoint {path}: is a folder, not a checkpoint file")
    if size > MAX_BYTES:
        raise ValueError(f"checkpoint {path}: {size} bytes is larger than the {MAX_BYTES} allowed")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        first = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else ""
        raise ValueError(
            f"checkpoint {path}: not a readable mrta checkpoint (truncated, "
            f"corrupt or not a torch file: {type(exc).__name__}: {first})"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise ValueError(f"checkpoint {path}: format {found!r} is not {FORMAT!r}")
    meta_text, tensors, digest = payload.get("meta"), payload.get("tensors"), payload.get("digest")
    if (
        not isinstance(meta_text, str)
        or not isinstance(tensors, dict)
        or not isinstance(digest, str)
        or not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in tensors.items())
    ):
        raise ValueError(f"checkpoint {path}: malformed (meta, tensors or digest missing)")
    if _digest(meta_text, tensors) != digest:
        raise ValueError(
            f"checkpoint {path}: digest mismatch: the file was modified or "
            "corrupted after it was written"
        )
    try:
        meta = json.loads(meta_text)
        name, arch = meta["model"], meta["arch"]
        training, resume = meta.get("training") or {}, meta.get("resume")
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"checkpoint {path}: malformed metadata ({exc})") from None
    if name not in MODELS or not isinstance(arch, dict):
        raise ValueError(f"checkpoint {path}: model {name!r} is not one of {', '.join(MODELS)}")
    if model is not None and name != model:
        raise ValueError(f"checkpoint {path}: holds a {name!r} model, not {model!r} (incompatible)")
    weights = {k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")}
    rest = {k: v for k, v in tensors.items() if not k.startswith("model.")}
    return Checkpoint(name, arch, weights, training, resume, rest)


def network_class(model: str) -> type[nn.Module]:
    """The network class of ``model``."""
    if model == "capam":
        from mrta.nn.capam import CapAMNet

        return CapAMNet
    if model == "bigcam":
        from mrta.nn.bigcam import BiGCAMNet

        return BiGCAMNet
    raise ValueError(f"model: {model!r} must be one of {', '.join(MODELS)}")


def build_network(checkpoint: Checkpoint, source: str = "checkpoint") -> nn.Module:
    """The network of ``checkpoint`` with its weights loaded (eval mode)."""
    cls = network_class(checkpoint.model)
    try:
        net = cls(**checkpoint.arch)
    except TypeError as exc:
        raise ValueError(
            f"{source}: architecture {checkpoint.arch} does not fit "
            f"{cls.__name__} ({exc}): incompatible"
        ) from None
    expected = net.state_dict()
    missing = sorted(set(expected) - set(checkpoint.weights))
    unexpected = sorted(set(checkpoint.weights) - set(expected))
    if missing or unexpected:
        raise ValueError(
            f"{source}: weights do not fit the {checkpoint.model} architecture "
            f"(missing {missing[:3]}, unexpected {unexpected[:3]}): incompatible"
        )
    for key, tensor in checkpoint.weights.items():
        if tensor.shape != expected[key].shape or tensor.dtype != expected[key].dtype:
            raise ValueError(
                f"{source}: weight {key} has shape {tuple(tensor.shape)} "
                f"{tensor.dtype}, the architecture needs "
                f"{tuple(expected[key].shape)} {expected[key].dtype}: incompatible"
            )
        if not torch.isfinite(tensor).all():
            raise ValueError(f"{source}: weight {key} is not finite")
    net.load_state_dict(checkpoint.weights)
    return net.eval()


def load_network(path: str | os.PathLike[str], model: str) -> tuple[nn.Module, Checkpoint]:
    """Read a checkpoint of ``model`` and build its network."""
    checkpoint = load_checkpoint(path, model)
    return build_network(checkpoint, f"checkpoint {path}"), checkpoint


def model_checkpoint(net: nn.Module, training: dict[str, Any] | None = None) -> Checkpoint:
    """A model-only checkpoint of a network (CapAMNet or BiGCAMNet)."""
    return Checkpoint(net.kind, dict(net.arch), net.state_dict(), dict(training or {}))


# ---- shipped models -----------------------------------------------------------------------
def shipped_models(model: str) -> dict[str, Path]:
    """The models shipped with the ``mrta_plugins.<model>`` package, by name."""
    try:
        folder = resources.files(f"mrta_plugins.{model}") / "models"
    except ModuleNotFoundError:
        return {}
    if not folder.is_dir():
        return {}
    return {
        Path(entry.name).stem: Path(str(entry))
        for entry in folder.iterdir()
        if entry.name.endswith(".pt")
    }


def resolve_checkpoint(model: str, checkpoint: str | os.PathLike[str] | None) -> Path:
    """The file behind a plugin's ``checkpoint=`` option.

    None means the shipped model ``default``; an existing file is used as is; a folder means
    its ``model.pt`` (the final model of ``mrta train --out FOLDER``); any other plain name is
    a shipped model.
    """
    shipped = shipped_models(model)
    how = (
        f"train one with `mrta train {model} --out runs/{model}` and pass "
        f"checkpoint='runs/{model}/model.pt' (mrta run --allocator {model} --checkpoint "
        f"runs/{model}/model.pt)"
    )
    if checkpoint is None:
        if "default" in shipped:
            return shipped["default"]
        raise ValueError(
            f"{model}: no trained model is shipped with this installation "
            f"(mrta_plugins/{model}/models/default.pt is missing); {how}"
        )
    path = Path(checkpoint)
    if path.is_file():
        return path
    if path.is_dir():
        if (path / "model.pt").is_file():
            return path / "model.pt"
        raise ValueError(f"{model}: checkpoint folder {path} has no model.pt")
    name = str(checkpoint)
    if name in shipped:
        return shipped[name]
    known = ", ".join(sorted(shipped)) or "none"
    raise ValueError(
        f"{model}: checkpoint {name!r} is neither a file nor a shipped model "
        f"(shipped: {known}); {how}"
    )
