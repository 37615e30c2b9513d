"""Checkpoint files of the learned allocators (``mrta-checkpoint/1``).

A checkpoint is one ``torch.save`` file holding only tensors and strings, read back with
``torch.load(weights_only=True)`` (no pickled code is ever executed)::

    {"format": "mrta-checkpoint/1",
     "meta": "<JSON>",          # model name, architecture, training metadata, resume state
     "tensors": {name: tensor}, # "model.*" weights; "optimizer.*", "rng.*" when resumable
     "digest": "<sha256>"}      # over meta and every tensor: a changed byte is detected

``meta`` holds ``model`` (the name of a registered learned model, :mod:`mrta.rl.learned`),
``arch`` (the network's hyperparameters), ``observation`` (the observation version the network
reads, ``"v0"`` or ``"v1"``: docs/env.md; files written before v1 existed have none and read
``"v0"``), ``training`` (steps, seed, options, versions,
warm-start report) and, in checkpoints written during training, ``resume`` (counters, optimizer
scalars, RNG and env states). The network is built by the learned model registered under
``model``. Any problem (missing, truncated, corrupt, not a checkpoint, a file holding Python
objects, another model, hyperparameters out of range, weights that do not fit the architecture)
is a ValueError that says which, in our words. Files are written atomically.

The digest detects corruption (a flipped bit, a truncated copy), not tampering: anyone who can
edit the file can recompute it. What keeps a hostile file harmless is the loader: tensors and
strings only (no code runs), and every size checked before anything is allocated (the
network the hyperparameters describe must be the one the file's weights fill, checked on
torch's meta device).

Shipped models are package data: ``<package>/models/<name>.pt`` of the plugin's package
(``mrta_plugins.capam`` for CapAM); the plugins resolve ``checkpoint=None`` to the shipped
``default`` model.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import pickle
import re
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from importlib import resources
from itertools import chain
from pathlib import Path
from typing import Any

import torch
from torch import nn

from mrta import plugins
from mrta.features import OBSERVATIONS
from mrta.files import atomic_write, read_bytes
from mrta.rl.learned import learned_model

FORMAT = "mrta-checkpoint/1"
#: Largest checkpoint file read (bytes); also the most a network built from one may hold.
MAX_BYTES = 2 * 1024**3


@dataclass
class Checkpoint:
    """The content of a checkpoint file.

    Attributes:
        model: the registered learned model's name ("capam", "bigcam", ...).
        arch: the network's constructor arguments.
        weights: the network's state_dict.
        training: training metadata (JSON-ready).
        resume: the resume state (JSON-ready), None in a model-only file.
        tensors: further tensors of the resume state (optimizer, RNG), by name.
        observation: the observation version the network reads ("v0", "v1"; docs/env.md).
    """

    model: str
    arch: dict[str, Any]
    weights: dict[str, torch.Tensor]
    training: dict[str, Any] = field(default_factory=dict)
    resume: dict[str, Any] | None = None
    tensors: dict[str, torch.Tensor] = field(default_factory=dict)
    observation: str = "v0"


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
    """Write ``checkpoint`` to ``path`` atomically; returns the path.

    ``checkpoint.model`` must be a registered learned model (the loader builds its network).
    """
    if not isinstance(checkpoint.model, str) or not checkpoint.model:
        raise ValueError(f"model: {checkpoint.model!r} must be a learned model's name")
    try:
        plugins.registry().get("learned", checkpoint.model)
    except ValueError as exc:
        raise ValueError(f"model: {exc}") from None
    if checkpoint.observation not in OBSERVATIONS:
        raise ValueError(
            f"observation: {checkpoint.observation!r} must be one of {', '.join(OBSERVATIONS)}"
        )
    tensors = {f"model.{k}": v.detach().cpu().clone() for k, v in checkpoint.weights.items()}
    for name, tensor in checkpoint.tensors.items():
        tensors[name] = tensor.detach().cpu().clone()
    meta = json.dumps(
        {
            "model": checkpoint.model,
            "arch": checkpoint.arch,
            "observation": checkpoint.observation,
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


def _refused(path: Path, exc: Exception) -> ValueError:
    """Why torch could not read ``path``, in our words (never torch's advice to load unsafely)."""
    text = str(exc)
    if isinstance(exc, pickle.UnpicklingError) and "GLOBAL" in text:
        found = re.search(r"GLOBAL ([\w.]{1,120})", text)
        what = f" ({found.group(1)})" if found else ""
        return ValueError(
            f"checkpoint {path}: not a readable mrta checkpoint: refused because it holds a "
            f"Python object{what} besides tensors, numbers and strings. An mrta checkpoint "
            "never does, so this file was not written by mrta or was altered; nothing in it "
            "was run. Use a checkpoint written by `mrta train`."
        )
    if isinstance(exc, (EOFError, RuntimeError, pickle.UnpicklingError)):
        return ValueError(
            f"checkpoint {path}: not a readable mrta checkpoint: truncated, corrupt or not a "
            f"torch file ({type(exc).__name__}); nothing in it was run"
        )
    return ValueError(
        f"checkpoint {path}: not a readable mrta checkpoint ({type(exc).__name__}); nothing in "
        "it was run"
    )


def load_checkpoint(path: str | os.PathLike[str], model: str | None = None) -> Checkpoint:
    """Read and verify a checkpoint (``model``: the model it must hold, if given).

    At most :data:`MAX_BYTES` are read, and only from a regular file; the file is unpickled
    with ``torch.load(weights_only=True)``, which rebuilds tensors, numbers and strings and
    refuses anything else, so no code in a file ever runs.
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"checkpoint {path}: is a folder, not a checkpoint file")
    try:
        data = read_bytes(path, MAX_BYTES)
    except ValueError as exc:
        raise ValueError(f"checkpoint {exc}") from None
    try:
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:
        raise _refused(path, exc) from None
    del data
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
            f"checkpoint {path}: digest mismatch: the file was corrupted (or edited) after it "
            "was written"
        )
    try:
        meta = json.loads(meta_text)
        name, arch = meta["model"], meta["arch"]
        training, resume = meta.get("training") or {}, meta.get("resume")
        observation = meta.get("observation", "v0")
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"checkpoint {path}: malformed metadata ({exc})") from None
    if not isinstance(name, str) or not name or not isinstance(arch, dict):
        raise ValueError(f"checkpoint {path}: model {name!r} or its architecture is malformed")
    if not isinstance(training, dict) or not (resume is None or isinstance(resume, dict)):
        raise ValueError(f"checkpoint {path}: malformed metadata (training or resume)")
    if observation not in OBSERVATIONS:
        raise ValueError(
            f"checkpoint {path}: observation {observation!r} is not one of "
            f"{', '.join(OBSERVATIONS)} (written by a newer mrta?)"
        )
    if model is not None and name != model:
        raise ValueError(f"checkpoint {path}: holds a {name!r} model, not {model!r} (incompatible)")
    weights = {k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")}
    rest = {k: v for k, v in tensors.items() if not k.startswith("model.")}
    return Checkpoint(name, arch, weights, training, resume, rest, observation)


def network_skeleton(
    network: Callable[..., nn.Module],
    arch: dict[str, Any],
    source: str = "checkpoint",
    model: str = "",
) -> nn.Module:
    """``network(**arch)`` built on torch's meta device: shapes only, no memory.

    ValueError when the hyperparameters do not fit the network's signature, are refused by
    it, or describe a network larger than :data:`MAX_BYTES` (which no checkpoint could hold).
    """
    name = getattr(network, "__name__", "the network")
    try:
        with torch.device("meta"):
            skeleton = network(**arch)
    except TypeError as exc:
        raise ValueError(
            f"{source}: architecture {arch} does not fit {name} ({exc}): incompatible"
        ) from None
    except ValueError:
        raise  # the network's own check of a hyperparameter
    except Exception as exc:  # fail closed: a size that cannot be checked is not trusted
        raise ValueError(
            f"{source}: {name}(**{arch}) cannot be built on torch's meta device to check its "
            f"size first ({type(exc).__name__}: {exc})"
        ) from None
    tensors = chain(skeleton.parameters(), skeleton.buffers())
    size = sum(t.numel() * t.element_size() for t in tensors)
    if size > MAX_BYTES:
        raise ValueError(
            f"{source}: architecture {arch} describes a {model or name} network of "
            f"{size / 2**30:.1f} GiB, more than the {MAX_BYTES / 2**30:.0f} GiB allowed: "
            "refused before allocating"
        )
    return skeleton


def check_weights_fit(
    network: Callable[..., nn.Module],
    arch: dict[str, Any],
    weights: dict[str, torch.Tensor],
    source: str = "checkpoint",
    model: str = "",
) -> None:
    """ValueError unless ``network(**arch)`` is exactly the network ``weights`` fill.

    The network is built on torch's meta device (:func:`network_skeleton`), so hyperparameters
    read from a file that describe a huge network are refused before anything is allocated:
    the real network then holds no more than the weights already read (at most
    :data:`MAX_BYTES`).
    """
    what = model or getattr(network, "__name__", "the")
    expected = network_skeleton(network, arch, source, model).state_dict()
    missing = sorted(set(expected) - set(weights))
    unexpected = sorted(set(weights) - set(expected))
    if missing or unexpected:
        raise ValueError(
            f"{source}: weights do not fit the {what} architecture "
            f"(missing {missing[:3]}, unexpected {unexpected[:3]}): incompatible"
        )
    for key, tensor in weights.items():
        if tensor.shape != expected[key].shape or tensor.dtype != expected[key].dtype:
            raise ValueError(
                f"{source}: weight {key} has shape {tuple(tensor.shape)} "
                f"{tensor.dtype}, the architecture needs "
                f"{tuple(expected[key].shape)} {expected[key].dtype}: incompatible"
            )


def graft(
    checkpoint: Checkpoint,
    network: Callable[..., nn.Module],
    added: dict[str, Any],
    source: str = "checkpoint",
    regraft: bool = False,
) -> Checkpoint:
    """``checkpoint`` with architecture keys ``added`` grafted on: the trained weights, plus
    the weights those keys add as a fresh ``network(**arch)`` starts them.

    Only keys the network lists in its ``GRAFTS`` (key -> the weight names it adds) can be
    grafted, such as CapAM's ``distance_prior`` (docs/learned.md); ValueError otherwise, or
    when a key is there already (unless ``regraft``: its value and its weights are then set
    afresh, e.g. a distance prior's gain restarted at another value) or the weights do not fit.
    """
    grafts: dict[str, tuple[str, ...]] = getattr(network, "GRAFTS", {})
    for key in added:
        if key in checkpoint.arch and not (regraft and key in grafts):
            raise ValueError(f"{source}: its network has {key} = {checkpoint.arch[key]!r} already")
        if key not in grafts:
            raise ValueError(
                f"{source}: {key!r} cannot be added to a trained network "
                f"(graftable: {', '.join(sorted(grafts)) or 'none'})"
            )
    check_weights_fit(network, checkpoint.arch, checkpoint.weights, source, checkpoint.model)
    arch = {**checkpoint.arch, **added}
    fresh = network(**arch).state_dict()
    weights = dict(checkpoint.weights)
    for key in added:
        for name in grafts[key]:
            weights[name] = fresh[name].detach().clone()
    return replace(checkpoint, arch=arch, weights=weights)


def build_network(
    checkpoint: Checkpoint,
    source: str = "checkpoint",
    network: Callable[..., nn.Module] | None = None,
) -> nn.Module:
    """The network of ``checkpoint`` with its weights loaded (eval mode).

    ``network`` builds it (``network(**arch)``); by default the ``network`` of the learned
    model registered as ``checkpoint.model``. Sizes are checked first (:func:`check_weights_fit`).
    """
    if network is None:
        network = learned_model(checkpoint.model).network
    check_weights_fit(network, checkpoint.arch, checkpoint.weights, source, checkpoint.model)
    for key, tensor in checkpoint.weights.items():
        if not torch.isfinite(tensor).all():
            raise ValueError(f"{source}: weight {key} is not finite")
    net = network(**checkpoint.arch)
    reads = getattr(net, "observation", checkpoint.observation)
    if reads != checkpoint.observation:
        raise ValueError(
            f"{source}: the file says its network reads observation {checkpoint.observation!r} "
            f"but its architecture reads {reads!r}: incompatible"
        )
    net.load_state_dict(checkpoint.weights)
    #: The units the network was trained in (``mrta train --units``; "paper" before there was a
    #: choice): what a plugin's ``units="auto"`` reads.
    setattr(net, "units", trained_units(checkpoint))  # noqa: B010 - nn.Module typing
    #: The decision-time settings the file asks of the plugin that plays it (``decision``).
    setattr(net, "decision", decision_settings(checkpoint, source))  # noqa: B010
    return net.eval()


def decision_settings(checkpoint: Checkpoint, source: str = "checkpoint") -> dict[str, float]:
    """The decision-time settings a checkpoint records for the plugin that plays it (its
    training metadata's ``decision``, such as CapAM's ``expert_bonus``; ``{}`` where it has
    none): numbers a plugin option of the same name overrides, not weights, so that PPO from
    the file (``--init-from``) trains the network without them. A ValueError naming the key if
    one is not a finite number."""
    settings = checkpoint.training.get("decision", {})
    if not isinstance(settings, dict):
        raise ValueError(f"{source}: training.decision must be a dict, got {settings!r}")
    out: dict[str, float] = {}
    for key, value in settings.items():
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not number or not math.isfinite(value):
            raise ValueError(f"{source}: training.decision.{key} = {value!r} is not a number")
        out[str(key)] = float(value)
    return out


def trained_units(checkpoint: Checkpoint) -> str:
    """The units a checkpoint's network was trained in: its training config's ``units``
    (``"paper"`` or ``"scenario"``; ``"paper"`` where the config has none)."""
    config = checkpoint.training.get("config")
    units = config.get("units") if isinstance(config, dict) else None
    return units if isinstance(units, str) else "paper"


def load_network(
    path: str | os.PathLike[str],
    model: str,
    network: Callable[..., nn.Module] | None = None,
) -> tuple[nn.Module, Checkpoint]:
    """Read a checkpoint of ``model`` and build its network (``network``: as
    :func:`build_network`; a plugin passes its own class and needs no stable-baselines3)."""
    checkpoint = load_checkpoint(path, model)
    return build_network(checkpoint, f"checkpoint {path}", network), checkpoint


def model_checkpoint(
    net: nn.Module, training: dict[str, Any] | None = None, model: str | None = None
) -> Checkpoint:
    """A model-only checkpoint of a network (``model``: its learned model's name, default the
    network's ``kind`` attribute)."""
    name = model if model is not None else getattr(net, "kind", "")
    arch = getattr(net, "arch", None)
    if not isinstance(arch, dict):
        raise ValueError(f"net: {type(net).__name__} has no arch dict (its hyperparameters)")
    observation = getattr(net, "observation", "v0")
    return Checkpoint(
        name, dict(arch), net.state_dict(), dict(training or {}), observation=observation
    )


# ---- shipped models -----------------------------------------------------------------------
def shipped_models(package: str) -> dict[str, Path]:
    """The models shipped in the ``models/`` folder of the (plugin) package ``package``, by
    name (``{"default": .../models/default.pt}``)."""
    try:
        folder = resources.files(package) / "models"
    except ModuleNotFoundError:
        return {}
    if not folder.is_dir():
        return {}
    return {
        Path(entry.name).stem: Path(str(entry))
        for entry in folder.iterdir()
        if entry.name.endswith(".pt")
    }


def resolve_checkpoint(
    model: str, checkpoint: str | os.PathLike[str] | None, package: str | None = None
) -> Path:
    """The file behind a plugin's ``checkpoint=`` option.

    None means the shipped model ``default``; an existing file is used as is; a folder means
    its ``model.pt`` (the final model of ``mrta train --out FOLDER``); any other plain name is
    a shipped model (of ``package``, as :func:`shipped_models`).
    """
    shipped = shipped_models(package) if package else {}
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
            f"({package or 'no package'}: models/default.pt is missing); {how}"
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
