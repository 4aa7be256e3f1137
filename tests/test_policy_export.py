"""The estimator artefact (policy/export.py): export, load, parity with the eager model, refusals."""

from __future__ import annotations

import json
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from test_policy_model import CONFIGS, IDS, make_net, raw_inputs

from goatd.base import contract as tables
from policy.export import (
    FORMAT,
    FORMAT_VERSION,
    META_ENTRY,
    ArtefactError,
    ContractMismatchError,
    contract,
    export,
    load,
    update_metadata,
)
from policy.model import BeliefEncoder, EncoderConfig
from policy.numpy_net import EstimatorInputError, NumpyNet

CALLER_META = {
    "dataset_sha256": "ab" * 32,
    "git_revision": "0123456789abcdef0123456789abcdef01234567",
    "metrics": {"frame_points_rmse_mm": 12.5, "scenarios": ["A", "E"]},
}


@pytest.fixture(autouse=True)
def _restore_threads() -> Iterator[None]:
    # load() sets torch's process-wide thread count; the rest of the suite keeps its own.
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def net() -> BeliefEncoder:
    return make_net(EncoderConfig())


@pytest.fixture
def artefact(tmp_path: Path, net: BeliefEncoder) -> Path:
    path = tmp_path / "estimator.pt"
    export(net, path, CALLER_META)
    return path


def rewrite_metadata(source: Path, target: Path, meta: dict[str, object] | str | None) -> None:
    """A copy of ``source`` with its metadata entry replaced (None: left out)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        module = torch.jit.load(str(source))
        extra = {} if meta is None else {META_ENTRY: meta if isinstance(meta, str) else json.dumps(meta)}
        torch.jit.save(module, str(target), _extra_files=extra)


def file_metadata(path: Path) -> dict[str, object]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        extra = {META_ENTRY: ""}
        torch.jit.load(str(path), _extra_files=extra)
    return dict(json.loads(extra[META_ENTRY]))


def test_metadata_round_trip(artefact: Path, net: BeliefEncoder) -> None:
    estimator = load(artefact)
    meta = estimator.metadata
    assert meta["format"] == FORMAT and meta["format_version"] == FORMAT_VERSION
    assert meta["contract"] == contract()
    assert meta["architecture"] == net.config.to_dict()
    for key, value in CALLER_META.items():
        assert meta[key] == value
    c = contract()
    assert c["inputs"][19] == ["winches.tendon_length.left", "m"]
    assert c["untrusted_inputs"] == [19, 20] and c["width_left_points"] == [0, 2]
    assert c["width_right_points"] == [3, 5] and c["rate_hz"] == tables.RATE_HZ
    assert len(c["outputs"]) == tables.N_OUTPUTS
    assert estimator.config == net.config


@pytest.mark.parametrize("runtime", ["auto", "interpreter"])
@pytest.mark.parametrize("config", CONFIGS, ids=IDS)
def test_loaded_artefact_steps_like_the_eager_model(tmp_path: Path, config: EncoderConfig, runtime: str) -> None:
    # The parity test: side by side over a long sequence, hidden state carried by both.
    net = make_net(config, seed=3)
    export(net, tmp_path / "e.pt", {})
    estimator = load(tmp_path / "e.pt", runtime=runtime)
    h = net.initial_state()
    worst = 0.0
    with torch.no_grad():
        for x in raw_inputs(net, 1500, seed=4):
            y, h = net.forward_step(torch.tensor(x, dtype=torch.float32), h)
            y_artefact = estimator.step(x)
            worst = max(worst, float(np.abs(y.numpy() - y_artefact).max()))
    assert y_artefact.shape == (tables.N_OUTPUTS,) and y_artefact.dtype == np.float32
    assert worst <= 1e-5
    assert np.allclose(estimator.hidden_state, h.numpy(), atol=1e-6)


def test_numpy_net_from_the_artefact_matches_it(artefact: Path) -> None:
    estimator = load(artefact)
    twin = NumpyNet(estimator.state_dict(), estimator.metadata["architecture"])
    inputs = raw_inputs(make_net(EncoderConfig()), 1000, seed=5)
    worst = max(float(np.abs(estimator.step(x) - twin.step(x)).max()) for x in inputs)
    assert worst <= 1e-4


def test_reset_returns_to_the_initial_state(artefact: Path) -> None:
    estimator = load(artefact)
    assert not estimator.hidden_state.any()  # warm-up leaves no trace
    inputs = raw_inputs(make_net(EncoderConfig()), 50, seed=6)
    first = np.array([estimator.step(x) for x in inputs])
    assert estimator.hidden_state.any()
    again = np.array([estimator.step(x) for x in inputs])
    assert not np.allclose(first, again)  # the state carried over
    estimator.reset()
    assert not estimator.hidden_state.any()
    assert np.array_equal(np.array([estimator.step(x) for x in inputs]), first)


def test_bad_input_is_refused_and_leaves_the_state(artefact: Path) -> None:
    estimator = load(artefact)
    x = raw_inputs(make_net(EncoderConfig()), 1)[0]
    estimator.step(x)
    before = estimator.hidden_state
    for bad in (np.full(21, np.inf), x[:20], np.zeros((1, 21))):
        with pytest.raises(EstimatorInputError):
            estimator.step(bad)
    assert np.array_equal(estimator.hidden_state, before)


def test_static_runtime_steps_the_frozen_graph_exactly_as_the_interpreter(artefact: Path) -> None:
    static, interpreted = load(artefact, runtime="static"), load(artefact, runtime="interpreter")
    assert (static.runtime, interpreted.runtime) == ("static", "interpreter")
    assert load(artefact).runtime == "static"  # this torch has it, so auto takes it
    kept = []
    for x in raw_inputs(make_net(EncoderConfig()), 300, seed=8):
        y = static.step(x)
        np.testing.assert_array_equal(y, interpreted.step(x))
        kept.append((y, y.copy()))
    np.testing.assert_array_equal(static.hidden_state, interpreted.hidden_state)
    # The step's one input buffer and Static Runtime's planned buffers never show through an output kept.
    assert all(np.array_equal(y, copy) for y, copy in kept)


def test_a_torch_without_static_runtime_falls_back_to_the_interpreter(
    artefact: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delattr(torch._C, "_jit_to_static_module")
    assert load(artefact).runtime == "interpreter"
    with pytest.raises(ArtefactError, match="has no Static Runtime"):
        load(artefact, runtime="static")
    with pytest.raises(ValueError, match="runtime must be one of"):
        load(artefact, runtime="onnx")


def test_input_of_other_types_is_converted_or_refused(artefact: Path) -> None:
    estimator = load(artefact)
    x = raw_inputs(make_net(EncoderConfig()), 1)[0]
    from_list = estimator.step(list(x))
    estimator.reset()
    np.testing.assert_array_equal(from_list, estimator.step(x.astype(np.float32)))
    for bad in (["a"] * 21, [None] * 21, 1.0):
        with pytest.raises(EstimatorInputError):
            estimator.step(bad)


def test_load_sets_one_thread(artefact: Path) -> None:
    torch.set_num_threads(2)
    load(artefact)
    assert torch.get_num_threads() == 1
    torch.set_num_threads(2)
    load(artefact, threads=None)
    assert torch.get_num_threads() == 2


def test_export_replaces_atomically_and_leaves_no_temporary(tmp_path: Path, net: BeliefEncoder) -> None:
    path = tmp_path / "models" / "estimator.pt"
    export(make_net(EncoderConfig(), seed=9), path, {"git_revision": "old"})
    export(net, path, {"git_revision": "new"})
    assert [p.name for p in path.parent.iterdir()] == ["estimator.pt"]
    assert load(path).metadata["git_revision"] == "new"


def test_export_refuses_reserved_or_non_json_metadata(tmp_path: Path, net: BeliefEncoder) -> None:
    with pytest.raises(ValueError, match="reserved"):
        export(net, tmp_path / "a.pt", {"contract": {}})
    with pytest.raises(ValueError, match="JSON"):
        export(net, tmp_path / "b.pt", {"metrics": {"rmse": float("nan")}})
    with pytest.raises(ValueError, match="JSON"):
        export(net, tmp_path / "c.pt", {"path": Path("x")})
    assert list(tmp_path.iterdir()) == []


def test_missing_and_corrupt_files_are_refused(tmp_path: Path, artefact: Path) -> None:
    with pytest.raises(ArtefactError, match="no estimator file"):
        load(tmp_path / "absent.pt")
    noise = tmp_path / "noise.pt"
    noise.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(ArtefactError, match="not a readable TorchScript file"):
        load(noise)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(artefact.read_bytes()[:2000])
    with pytest.raises(ArtefactError, match="not a readable TorchScript file"):
        load(truncated)
    pickle = tmp_path / "pickle.pt"
    torch.save({"weights": torch.zeros(3)}, pickle)
    with pytest.raises(ArtefactError, match="not a readable TorchScript file"):
        load(pickle)


def test_files_without_good_metadata_are_refused(tmp_path: Path, artefact: Path) -> None:
    meta = file_metadata(artefact)
    cases: list[tuple[dict[str, object] | str | None, str]] = [
        (None, "no goatd/meta.json"),
        ("{not json", "not JSON"),
        ([1, 2], "not a goatd.estimator"),
        ({**meta, "format": "other"}, "not a goatd.estimator"),
        ({**meta, "format_version": FORMAT_VERSION + 1}, "format version 2"),
        ({**meta, "architecture": {**meta["architecture"], "heads": 2}}, "bad architecture"),
    ]
    for i, (bad, message) in enumerate(cases):
        target = tmp_path / f"bad{i}.pt"
        rewrite_metadata(artefact, target, bad)
        with pytest.raises(ArtefactError, match=message):
            load(target)


def test_a_different_contract_is_refused(tmp_path: Path, artefact: Path) -> None:
    meta = file_metadata(artefact)
    table = contract()
    swapped = list(table["inputs"])
    swapped[19], swapped[20] = swapped[20], swapped[19]
    cases: list[tuple[dict[str, object], str]] = [
        ({**table, "inputs": swapped}, "inputs: at 19: file has .*right"),
        ({**table, "untrusted_inputs": [19]}, "untrusted_inputs: file has 1 entries, this build 2"),
        ({**table, "rate_hz": 50.0}, "rate_hz: file has 50.0, this build 20.0"),
        ({k: v for k, v in table.items() if k != "width_left_points"}, "width_left_points: missing"),
        ({**table, "extra_table": []}, "extra_table: unknown to this build"),
    ]
    for i, (bad, message) in enumerate(cases):
        target = tmp_path / f"contract{i}.pt"
        rewrite_metadata(artefact, target, {**meta, "contract": bad})
        with pytest.raises(ContractMismatchError, match=message):
            load(target)
    rewrite_metadata(artefact, tmp_path / "none.pt", {k: v for k, v in meta.items() if k != "contract"})
    with pytest.raises(ContractMismatchError, match="no contract tables"):
        load(tmp_path / "none.pt")


def test_a_torchscript_file_that_is_not_the_step_is_refused(tmp_path: Path, artefact: Path) -> None:
    other = tmp_path / "linear.pt"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        traced = torch.jit.trace(torch.nn.Linear(21, 45), torch.zeros(21))
        torch.jit.save(traced, str(other), _extra_files={META_ENTRY: json.dumps(file_metadata(artefact))})
    with pytest.raises(ArtefactError, match="does not run"):
        load(other)


def test_torchscript_deprecation_is_handled_here_and_only_here(tmp_path: Path, net: BeliefEncoder) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        export(net, tmp_path / "e.pt", {})
        load(tmp_path / "e.pt")
    assert [w for w in caught if issubclass(w.category, DeprecationWarning)] == []
    # torch still warns outside policy.export, in the wording the filter matches: when torch rewords it (or stops
    # warning because TorchScript is gone), this fails and policy/export.py needs a look.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        torch.jit.load(str(tmp_path / "e.pt"))
    assert any(
        issubclass(w.category, DeprecationWarning) and str(w.message).startswith("`torch.jit.load` is deprecated")
        for w in caught
    )


def test_metadata_can_be_added_after_training_without_touching_the_network(artefact: Path) -> None:
    before = load(artefact)
    rng = np.random.default_rng(4)
    inputs = rng.normal(0.0, 1.0, (30, tables.N_INPUTS)).astype(np.float32)
    expected = [before.step(row) for row in inputs]
    written = update_metadata(artefact, {"metrics": {"evaluation": {"frame_points_mm": 12.5}}})
    assert written["metrics"] == {"evaluation": {"frame_points_mm": 12.5}}
    after = load(artefact)
    assert after.metadata["metrics"] == {"evaluation": {"frame_points_mm": 12.5}}
    assert after.metadata["contract"] == before.metadata["contract"]
    assert all(np.array_equal(after.step(row), y) for row, y in zip(inputs, expected, strict=True))
    assert oct(artefact.stat().st_mode & 0o777) == "0o644"
    with pytest.raises(ValueError, match="reserved"):
        update_metadata(artefact, {"format": "other"})
    # The same metadata again leaves the file's bytes alone (a committed artefact does not churn).
    written_bytes = artefact.read_bytes()
    update_metadata(artefact, {"metrics": {"evaluation": {"frame_points_mm": 12.5}}})
    assert artefact.read_bytes() == written_bytes
