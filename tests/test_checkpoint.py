"""mrta.rl.checkpoint: round trip, and a clear ValueError for every bad file."""

from __future__ import annotations

import io
import os
import pickle
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from mrta import Allocator, generate_scenario
from mrta.nn.inputs import from_state
from mrta.rl import checkpoint as ckpt
from mrta.rl.checkpoint import (
    FORMAT,
    Checkpoint,
    build_network,
    load_checkpoint,
    load_network,
    model_checkpoint,
    resolve_checkpoint,
    save_checkpoint,
)
from mrta_plugins.bigcam.network import BiGCAMNet
from mrta_plugins.capam.network import CapAMNet

torch.set_num_threads(1)


@pytest.fixture()
def capam_file(tmp_path: Path) -> Path:
    torch.manual_seed(0)
    return save_checkpoint(
        tmp_path / "capam.pt", model_checkpoint(CapAMNet(hidden=16, heads=4), {"steps": 7})
    )


@pytest.mark.parametrize("cls", [CapAMNet, BiGCAMNet])
def test_round_trip_gives_the_same_network(tmp_path: Path, cls: type, first_decision) -> None:
    torch.manual_seed(1)
    net = cls(hidden=16, layers=1, powers=2, hops=1, heads=2).eval()
    path = save_checkpoint(tmp_path / "m.pt", model_checkpoint(net, {"steps": 123}))
    loaded, data = load_network(path, net.kind)
    assert data.arch == net.arch and data.training["steps"] == 123 and data.resume is None
    x = from_state(first_decision(generate_scenario(20, 4, seed=1)))
    with torch.no_grad():
        for a, b in zip(net(x), loaded(x), strict=False):
            assert torch.equal(a, b)
    assert not list(tmp_path.glob(".*.tmp"))  # written atomically, no temporary left


def test_extra_tensors_and_resume_state_round_trip(tmp_path: Path) -> None:
    net = CapAMNet(hidden=8, heads=2)
    extra = {
        "optimizer.state.0.step": torch.tensor(3.0),
        "rng.torch": torch.get_rng_state(),
        "rng.numpy_keys": torch.arange(5),
    }
    c = Checkpoint(
        "capam", net.arch, net.state_dict(), {"a": 1}, {"num_timesteps": 9, "big": 2**100}, extra
    )
    back = load_checkpoint(save_checkpoint(tmp_path / "r.pt", c))
    assert back.resume == {"num_timesteps": 9, "big": 2**100}
    assert set(back.tensors) == set(extra)
    assert torch.equal(back.tensors["rng.torch"], extra["rng.torch"])


def test_missing_folder_and_random_bytes(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="cannot read"):
        load_checkpoint(tmp_path / "nope.pt")
    with pytest.raises(ValueError, match="folder"):
        load_checkpoint(tmp_path)
    (tmp_path / "junk.pt").write_bytes(os.urandom(2000))
    with pytest.raises(ValueError, match="not a readable mrta checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")


def test_truncated_file(capam_file: Path) -> None:
    data = capam_file.read_bytes()
    for size in (0, 10, len(data) // 2, len(data) - 7):
        capam_file.write_bytes(data[:size])
        with pytest.raises(ValueError, match="checkpoint"):
            load_checkpoint(capam_file)


def test_tampered_weights_are_detected(capam_file: Path) -> None:
    payload = torch.load(capam_file, weights_only=True)
    name = next(k for k in payload["tensors"] if k.startswith("model."))
    payload["tensors"][name] = payload["tensors"][name] + 1e-3
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    capam_file.write_bytes(buffer.getvalue())
    with pytest.raises(ValueError, match="digest mismatch"):
        load_checkpoint(capam_file)
    payload["meta"] = payload["meta"].replace('"steps": 7', '"steps": 8')
    with pytest.raises(ValueError, match="digest"):
        torch.save(payload, capam_file)
        load_checkpoint(capam_file)


def test_pickled_code_is_never_executed(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"

    class Exploit:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    path = tmp_path / "evil.pt"
    with open(path, "wb") as handle:
        torch.save({"format": FORMAT, "x": Exploit()}, handle, pickle_module=pickle)
    with pytest.raises(ValueError, match="not a readable"):
        load_checkpoint(path)
    assert not marker.exists()


def test_not_a_checkpoint_and_wrong_format(tmp_path: Path) -> None:
    torch.save({"weights": torch.zeros(2)}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="format"):
        load_checkpoint(tmp_path / "other.pt")
    torch.save({"format": FORMAT, "meta": 3}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="malformed"):
        load_checkpoint(tmp_path / "bad.pt")


def test_incompatible_models_and_architectures(tmp_path: Path, capam_file: Path) -> None:
    with pytest.raises(ValueError, match="incompatible"):
        load_network(capam_file, "bigcam")
    with pytest.raises(ValueError, match="incompatible"):
        Allocator("bigcam", checkpoint=str(capam_file))
    c = load_checkpoint(capam_file)
    wrong = Checkpoint("capam", {**c.arch, "hidden": 32}, c.weights, c.training)
    with pytest.raises(ValueError, match="shape"):
        build_network(load_checkpoint(save_checkpoint(tmp_path / "w.pt", wrong)))
    unknown = Checkpoint("capam", {**c.arch, "colour": "red"}, c.weights)
    with pytest.raises(ValueError, match="architecture"):
        build_network(unknown)
    missing = Checkpoint("capam", c.arch, dict(list(c.weights.items())[1:]))
    with pytest.raises(ValueError, match="missing"):
        build_network(missing)
    bad_arch = Checkpoint("capam", {**c.arch, "heads": 3}, c.weights)
    with pytest.raises(ValueError, match="divisible"):
        build_network(bad_arch)
    nan = {k: v.clone() for k, v in c.weights.items()}
    key = next(iter(nan))
    nan[key].view(-1)[0] = float("nan")
    with pytest.raises(ValueError, match="not finite"):
        build_network(Checkpoint("capam", c.arch, nan))
    with pytest.raises(ValueError, match="model"):
        save_checkpoint(tmp_path / "x.pt", Checkpoint("gpt", {}, {}))


def test_resolve_checkpoint_paths_folders_and_shipped_names(
    tmp_path: Path, capam_file: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert resolve_checkpoint("capam", capam_file) == capam_file
    run = tmp_path / "run"
    run.mkdir()
    with pytest.raises(ValueError, match=r"no model.pt"):
        resolve_checkpoint("capam", run)
    (run / "model.pt").write_bytes(capam_file.read_bytes())
    assert resolve_checkpoint("capam", run) == run / "model.pt"
    monkeypatch.setattr(ckpt, "shipped_models", lambda package: {})
    with pytest.raises(ValueError, match=r"no trained model is shipped.*mrta train capam"):
        resolve_checkpoint("capam", None, "mrta_plugins.capam")
    with pytest.raises(ValueError, match="neither a file nor a shipped model"):
        resolve_checkpoint("capam", "nonexistent-name", "mrta_plugins.capam")
    monkeypatch.setattr(
        ckpt,
        "shipped_models",
        lambda package: {"default": capam_file, "small": capam_file},
    )
    assert resolve_checkpoint("capam", None, "mrta_plugins.capam") == capam_file
    assert resolve_checkpoint("capam", "small", "mrta_plugins.capam") == capam_file
    # A shipped default is a drop-in: the plugin loads it with no option.
    policy = Allocator("capam", check=True)
    episode = policy.run(generate_scenario(15, 3, seed=2))
    assert 0.0 <= episode.completion_rate <= 1.0


def test_shipped_models_are_package_data() -> None:
    for model in ("capam", "bigcam"):
        shipped = ckpt.shipped_models(f"mrta_plugins.{model}")
        assert all(p.suffix == ".pt" and p.parent.name == "models" for p in shipped.values())


def test_model_file_is_small(capam_file: Path) -> None:
    # The model-only file holds the weights (float32) plus a little metadata.
    net, _ = load_network(capam_file, "capam")
    n = sum(p.numel() for p in net.parameters())
    assert 4 * n <= capam_file.stat().st_size < 4 * n + 64_000  # every float32 weight, in it


def test_a_huge_width_is_refused_before_anything_is_allocated(tmp_path: Path) -> None:
    # A valid-looking file (its digest recomputed) whose hyperparameters ask for a network of
    # terabytes: refused with a ValueError naming the hyperparameter, never allocated.
    c = load_checkpoint(
        save_checkpoint(tmp_path / "small.pt", model_checkpoint(CapAMNet(hidden=8, heads=2)))
    )
    huge = save_checkpoint(
        tmp_path / "huge.pt", Checkpoint("capam", {**c.arch, "hidden": 2**20}, c.weights)
    )
    with pytest.raises(ValueError, match=r"hidden = 1048576 must be an integer from 1 to 4096"):
        load_network(huge, "capam")
    with pytest.raises(ValueError, match="hidden"):
        Allocator("capam", checkpoint=str(huge))

    # Whatever the network, its size is checked on torch's meta device against the weights
    # the file holds before the real one is built.
    class Square(torch.nn.Module):
        def __init__(self, width: int) -> None:
            super().__init__()
            self.arch = {"width": width}
            self.layer = torch.nn.Linear(width, width)

    weights = Square(2).state_dict()
    with pytest.raises(ValueError, match="more than the 2 GiB allowed"):
        build_network(Checkpoint("capam", {"width": 10**6}, weights), network=Square)
    with pytest.raises(ValueError, match=r"weight layer.weight has shape \(2, 2\).*incompatible"):
        build_network(Checkpoint("capam", {"width": 3}, weights), network=Square)
    assert build_network(Checkpoint("capam", {"width": 2}, weights), network=Square).arch == {
        "width": 2
    }


def test_a_refused_file_is_explained_in_our_words(tmp_path: Path) -> None:
    # torch's own text for a refused pickle reads as advice to load it unsafely; ours says why
    # it was refused and that nothing ran.
    class Exploit:
        def __reduce__(self):
            return (os.system, ("true",))

    path = tmp_path / "evil.pt"
    torch.save({"format": FORMAT, "x": Exploit()}, path, pickle_module=pickle)
    with pytest.raises(ValueError) as refused:
        load_checkpoint(path)
    message = str(refused.value)
    assert "refused because it holds a Python object" in message and "nothing in it" in message
    assert "weights_only" not in message and "Re-running" not in message
    (tmp_path / "junk.pt").write_bytes(b"PK\x03\x04" + os.urandom(500))
    with pytest.raises(ValueError, match="truncated, corrupt or not a torch file") as junk:
        load_checkpoint(tmp_path / "junk.pt")
    assert "weights_only" not in str(junk.value)


def test_a_checkpoint_names_a_registered_learned_model(tmp_path: Path, capam_file: Path) -> None:
    # Loading dispatches on the model the file names, through the registry.
    c = load_checkpoint(capam_file)
    payload = torch.load(capam_file, weights_only=True)
    payload["meta"] = payload["meta"].replace('"model": "capam"', '"model": "nobody"')
    payload["digest"] = ckpt._digest(payload["meta"], payload["tensors"])
    torch.save(payload, tmp_path / "nobody.pt")
    other = load_checkpoint(tmp_path / "nobody.pt")
    assert other.model == "nobody" and other.arch == c.arch
    with pytest.raises(ValueError, match=r"learned 'nobody' is not installed; installed: .*capam"):
        build_network(other)


def test_a_checkpoint_records_the_observation_its_network_reads(tmp_path: Path) -> None:
    torch.manual_seed(2)
    v1 = CapAMNet(hidden=16, heads=4, task_features=5, robot_features=8)
    path = save_checkpoint(tmp_path / "v1.pt", model_checkpoint(v1))
    loaded, data = load_network(path, "capam")
    assert data.observation == "v1" and loaded.observation == "v1"
    # A file written before v1 existed has no "observation": it reads v0.
    assert (
        load_checkpoint(Path(__file__).parents[1] / "plugins/capam/models/default.pt").observation
        == "v0"
    )
    # The file's word and its architecture must agree.
    lying = Checkpoint("capam", dict(v1.arch), v1.state_dict(), observation="v0")
    with pytest.raises(ValueError, match="reads observation 'v0' but its architecture reads 'v1'"):
        build_network(load_checkpoint(save_checkpoint(tmp_path / "lying.pt", lying)))
    with pytest.raises(ValueError, match="observation: 'v7' must be one of v0, v1"):
        save_checkpoint(tmp_path / "bad.pt", Checkpoint("capam", {}, {}, observation="v7"))
    with pytest.raises(ValueError, match="feature sizes: 5 task and 5 robot features match no"):
        CapAMNet(task_features=5, robot_features=5)
