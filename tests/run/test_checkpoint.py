"""Checkpoints from someone else (run/checkpoint.py): plain data only, every file checked, a bad one named on
every rank; the monitors' state round-trips through JSON and npz exactly. 1 and 2 ranks."""

from __future__ import annotations

import json
import math
import pickle
import re
import shutil

import numpy as np
import pytest
from conftest import REPO
from mpi4py import MPI

from impact_fenicsx.errors import CheckpointError
from impact_fenicsx.run import checkpoint

COMM = MPI.COMM_WORLD
COARSE = REPO / "scenes" / "coarse.toml"
AT_STEP = 30  # a checkpoint in mid-flight, before the contact (a second)


def _scene():
    from impact_fenicsx.config.scene import load_scene

    return load_scene(COARSE)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """A run folder holding the checkpoint of the coarse drop at step AT_STEP (written once), and the loop
    state there. Collective."""
    from impact_fenicsx.run.simulation import ImpactSimulation

    folder = tmp_path_factory.mktemp("written") if COMM.rank == 0 else None
    folder = type(tmp_path_factory.getbasetemp())(COMM.bcast(str(folder), root=0))
    sim = ImpactSimulation(_scene(), COMM)
    try:
        for rep in sim.steps():
            if rep.step == AT_STEP:
                extra = {"stress": {"rows": [(0.0, 1.5, 2), (1e-7, -math.inf, 3)], "peak": (1.0, None, "x"),
                                    "snapshots": {5e-6: {"sigma": np.arange(6.0).reshape(3, 2)}},
                                    "pressure": [np.ones(3), np.zeros(3)]}}
                checkpoint.save_checkpoint(sim, folder, extra=extra)
                return folder, rep.time
    finally:
        sim.destroy()
    raise AssertionError("the run ended before the checkpoint step")


@pytest.fixture
def copy(written, shared_tmp_path):
    """A fresh copy of the written run folder, to spoil. Collective."""
    folder = shared_tmp_path / "run"
    if COMM.rank == 0:
        shutil.copytree(written[0], folder)
    COMM.Barrier()
    return folder


def _resume(folder):
    """load_checkpoint into a new simulation of the same scene: (extra, loop time). Collective."""
    from impact_fenicsx.run.simulation import ImpactSimulation

    sim = ImpactSimulation(_scene(), COMM)
    try:
        extra = checkpoint.load_checkpoint(sim, folder)
        return extra, sim.state.t
    finally:
        sim.destroy()


def _on_rank0(fn):
    """fn() on rank 0, then every rank in step."""
    if COMM.rank == 0:
        fn()
    COMM.Barrier()


def _relist(folder, name):
    """Enter a changed file's size and SHA-256 in meta.json, as an author who wanted it read would."""
    meta_path = folder / "checkpoint" / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["files"][name] = checkpoint._file_entry(folder / "checkpoint" / name)
    meta_path.write_text(json.dumps(meta))


def test_the_monitor_state_round_trips_exactly():
    """Tuples, float dict keys, None, infinities, strings, arrays and a history of like arrays: decode gives
    back an equal object of the same types (floats through JSON's repr: bit for bit)."""
    state = {"rows": [(0.1, 2, "tau"), (1 / 3, -math.inf, None)], "peak": (1e-300, 7),
             "snapshots": {5e-6: {"sigma": np.linspace(0, 1, 8).reshape(4, 2), "time": 4.99e-6}, 2.5e-5: {}},
             "pressure": [np.arange(3.0), np.arange(3.0) / 7], "parts": [np.ones(2), np.ones(3), None],
             "flag": True, "empty": [], "ints": np.int64(3)}
    arrays = {}
    data = json.loads(json.dumps(checkpoint.encode(state, arrays)))
    back = checkpoint.decode(data, arrays)
    assert back["rows"] == state["rows"] and type(back["rows"][0]) is tuple
    assert back["peak"] == state["peak"] and back["flag"] is True and back["empty"] == [] and back["ints"] == 3
    assert sorted(back["snapshots"]) == [5e-6, 2.5e-5]  # float keys, exact
    np.testing.assert_array_equal(back["snapshots"][5e-6]["sigma"], state["snapshots"][5e-6]["sigma"])
    assert back["snapshots"][5e-6]["time"] == 4.99e-6
    # sigma, the two pressures stacked into one array, the two parts of unlike shapes
    assert len(back["pressure"]) == 2 and len(arrays) == 4
    for a, b in zip(back["pressure"], state["pressure"], strict=True):
        np.testing.assert_array_equal(a, b)
    assert back["parts"][2] is None and back["parts"][1].shape == (3,)


@pytest.mark.parametrize("bad", [np.array([{}], dtype=object), object(), {1, 2}])
def test_only_plain_data_goes_into_a_checkpoint(bad):
    with pytest.raises(TypeError, match="cannot store"):
        checkpoint.encode({"x": [bad]}, {})


@pytest.mark.parallel
def test_an_intact_checkpoint_resumes(written, copy):
    extra, t = _resume(copy)
    assert t == written[1]  # the loop time of the step it was written at, exactly
    assert extra["stress"]["rows"] == [(0.0, 1.5, 2), (1e-7, -math.inf, 3)]  # on every rank
    np.testing.assert_array_equal(extra["stress"]["snapshots"][5e-6]["sigma"], np.arange(6.0).reshape(3, 2))
    assert not list(copy.glob("checkpoint/*.pkl"))


@pytest.mark.parallel
def test_a_truncated_rank_file_is_named_on_every_rank(copy):
    """The last rank's file cut in half: every rank reads every rank file, so every rank stops with the
    same error naming it (no rank waits for another), before any state is touched."""
    name = f"rank{COMM.size - 1}.npz"
    path = copy / "checkpoint" / name
    size = COMM.bcast(path.stat().st_size if COMM.rank == 0 else None)  # rank 0's size, taken before it cuts
    _on_rank0(lambda: path.write_bytes(path.read_bytes()[: size // 2]))
    with pytest.raises(CheckpointError, match=rf"{name} has {size // 2} bytes, the checkpoint wrote {size}"):
        _resume(copy)


@pytest.mark.parallel
def test_a_truncated_file_listed_anew_is_still_named(copy):
    """Truncated, and meta.json made to agree: np.load's own failure (BadZipFile) then names the file."""
    name = f"rank{COMM.size - 1}.npz"
    path = copy / "checkpoint" / name

    def spoil():
        path.write_bytes(path.read_bytes()[:-100])
        _relist(copy, name)

    _on_rank0(spoil)
    with pytest.raises(CheckpointError, match=rf"cannot read .*{name}: BadZipFile.*\(truncated or corrupt\)"):
        _resume(copy)


@pytest.mark.parallel
@pytest.mark.parametrize("name", ["rank0.npz", "monitors.npz"])
def test_a_pickle_is_never_loaded(copy, name, shared_tmp_path):
    """A file replaced by a pickle that would create a file when unpickled, and listed in meta.json with its
    right size and digest: refused as pickled data, and the marker file never appears."""
    marker = shared_tmp_path / "the-pickle-ran"
    path = copy / "checkpoint" / name

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    def spoil():
        path.write_bytes(pickle.dumps(Payload()))
        _relist(copy, name)

    _on_rank0(spoil)
    with pytest.raises(CheckpointError, match=rf"{name} holds pickled data, which a resume never loads"):
        _resume(copy)
    assert not marker.exists()


@pytest.mark.parallel
def test_an_object_array_in_an_npz_is_refused(copy):
    name = "monitors.npz"
    path = copy / "checkpoint" / name

    def spoil():
        np.savez(path, a0=np.array([{"x": 1}], dtype=object))
        _relist(copy, name)

    _on_rank0(spoil)
    with pytest.raises(CheckpointError, match=rf"{name} holds pickled data"):
        _resume(copy)


@pytest.mark.parallel
@pytest.mark.parametrize("name", ["rank0.npz", "monitors.json", "monitors.npz"])
def test_a_missing_file_is_named(copy, name):
    _on_rank0(lambda: (copy / "checkpoint" / name).unlink())
    with pytest.raises(CheckpointError, match=rf"{copy / 'checkpoint' / name} is missing"):
        _resume(copy)


@pytest.mark.parallel
def test_a_corrupt_meta_json_is_named(copy):
    path = copy / "checkpoint" / "meta.json"
    _on_rank0(lambda: path.write_text(path.read_text()[:-10]))
    with pytest.raises(CheckpointError, match=r"cannot read .*meta\.json: .*\(truncated or corrupt\)"):
        _resume(copy)


@pytest.mark.parallel
def test_a_changed_file_is_refused(copy):
    """Same size, one byte flipped: the SHA-256 differs."""
    path = copy / "checkpoint" / "monitors.json"

    def spoil():
        text = path.read_text()
        path.write_text(text.replace("1.5", "2.5", 1))

    _on_rank0(spoil)
    with pytest.raises(CheckpointError, match=r"monitors\.json is not the file the checkpoint wrote"):
        _resume(copy)


@pytest.mark.parallel
def test_a_checkpoint_of_the_pickling_format_is_refused_unread(copy, shared_tmp_path):
    """A checkpoint of format 2 (its monitors in extra.pkl): refused by its version, the pickle never
    opened."""
    marker = shared_tmp_path / "the-pickle-ran"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    def spoil():
        meta_path = copy / "checkpoint" / "meta.json"
        meta = json.loads(meta_path.read_text())
        meta["version"] = 2
        meta_path.write_text(json.dumps(meta))
        (copy / "checkpoint" / "extra.pkl").write_bytes(pickle.dumps(Payload()))

    _on_rank0(spoil)
    with pytest.raises(CheckpointError, match="it is of format 2, this version reads 3"):
        _resume(copy)
    assert not marker.exists()


def test_no_pickle_in_checkpoint_reading():
    """The module that reads run folders imports no pickle and loads npz files with allow_pickle=False only."""
    source = (REPO / "impact_fenicsx" / "run" / "checkpoint.py").read_text()
    assert "import pickle" not in source and "pickle.load" not in source
    calls = re.findall(r"np\.load\(([^)]*\)[^)]*)\)", source)
    assert len(calls) == 1 and all("allow_pickle=False" in c for c in calls), calls


@pytest.mark.parallel
def test_a_file_bad_for_one_rank_only_ends_every_rank(copy, monkeypatch):
    """A file only the last rank cannot read (a folder not shared alike): that rank's error, named, on every
    rank, instead of the others waiting in the next collective."""
    real = checkpoint.read_npz

    def unreadable_here(path, entry):
        if COMM.rank == COMM.size - 1 and path.name == "monitors.npz":
            raise CheckpointError(f"cannot resume: {path} is missing")
        return real(path, entry)

    monkeypatch.setattr(checkpoint, "read_npz", unreadable_here)
    prefix = f"rank {COMM.size - 1}: " if COMM.size > 1 and COMM.rank != COMM.size - 1 else ""
    with pytest.raises(CheckpointError, match=rf"^{prefix}cannot resume: .*monitors\.npz is missing$"):
        _resume(copy)


# ------------------------------------------------------------- a resumed oblique frictional run (issue 18)
#: The coarse scene's ball on the 3D half model at 300 um (216 steps of 0.216 us, in contact from step 1 to 204,
#: the peak force at step 103), with output.checkpoint_every placing the run's last checkpoint in mid-contact.
OBLIQUE = {  # case: (overrides, checkpoint_every)
    # partial slip (psi1 = 1.0): the checkpoint at step 110, just after the peak, 0.77 of the area sticking;
    # after it the stick zone shrinks to nothing and three steps need the Tresca projection (stick-slip cycles)
    "partial-slip": (["ball.angle=20", "contact.friction=0.3"], 110),
}
FRICTION_KEYS = ("restitution", "restitution_tangential", "angular_velocity_final", "psi2", "friction_dissipation",
                 "tangential_impulse", "contact_time", "max_contact_force", "energy_max_rel_increase")
#: history.csv's columns that count iterations (they follow the CG's first guess) or are round-off (the ledger)
ITERATION_COLUMNS = ("lcp_iterations", "ksp_iterations", "ledger_residual")


def _csv(path) -> tuple[list[str], np.ndarray]:
    import csv

    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array([[float(v) for v in r] for r in rows[1:]])


@pytest.mark.parallel
@pytest.mark.parametrize("case", list(OBLIQUE))
def test_a_resumed_oblique_frictional_run_equals_the_uninterrupted_one(case, shared_tmp_path):
    """The run once, uninterrupted, writing a checkpoint every N steps (the last one, in mid-contact, stays in
    the folder); a copy resumed from it (run.py --resume) writes the same summary, history.csv and contact
    patch (the stick flags and friction forces included).

    Everything before the checkpoint comes back bitwise (history rows, the patch's records). After it the 3D
    step continues within its solvers' tolerances, not bitwise: the CG's first guess (the extrapolated
    increment) is not saved, so each CG stops at another point within its rtol 1e-8, and the friction fixed
    point, which stops at a change of the slip forces of FRICTION_TOL = 1e-8 of the largest mu lambda, at
    another iterate. Measured (1 rank; checkpoint at 110, and at 60 and 150 as well): the summary keys 1.6e-11
    (restitution) to 8.2e-10 (psi2, a difference v_x - R w_y over mu V_n; 3.3e-9 from step 150), the history's
    forces, energies and gaps at most 4.0e-9 (tangential force; 4.5e-9 from step 150) of their largest value;
    the stick fraction and the contact nodes equal. The bounds, 1e-7 relative, leave 20 times that; a friction
    state lost on resume (tangential_impulse) fails them. friction_uzawa_steps is checkpointed (it said 1
    instead of 3 before it went into LoopState) but not compared: since the projection is also taken where the
    fixed point crawls, the count turns on convergence rates that the CG's first guess moves (3 against 11
    measured after that change). The state the active set starts from (the stick
    flags and friction forces) changes only the iterations, the step's solution being unique: the first step
    after the resume takes the uninterrupted run's active-set iterations with it (4 at step 111) and 29 without
    it, checked here. The iteration counts
    later in the contact follow the CG's guess (they differ at the stick-slip edge, from step 166 on)."""
    from impact_fenicsx.config.scene import load_scene
    from impact_fenicsx.run.runner import run_scene

    overrides, every = OBLIQUE[case]
    full = shared_tmp_path / "full"
    scene = load_scene(REPO / "scenes" / "coarse.toml", ["mesh.size_contact=300e-6", "mesh.size_far=1.5e-3",
                                                         *overrides, f"output.checkpoint_every={every}",
                                                         "output.xdmf=false"])
    a = run_scene(scene, full, force=True, quiet=True)
    copy = shared_tmp_path / "resumed"
    if COMM.rank == 0:
        shutil.copytree(full, copy)
        for name in ("summary.json", "history.csv", "contact_patch.npz"):
            (copy / name).unlink()
    COMM.Barrier()
    k = json.loads((copy / "checkpoint" / "meta.json").read_text())["state"]["k"]
    assert k == every * (a["nsteps"] // every) and 1 < k < 204  # the last checkpoint, in mid-contact
    b = run_scene(load_scene(copy / "scene.toml"), copy, quiet=True, resume=True)
    assert b["resumed"] is True and b["nsteps"] == a["nsteps"]
    # the count of Tresca-finished steps is not compared: whether a step stalls into the projection turns on
    # its convergence rate, which the first guess (not checkpointed) moves; the results below are what agree
    # psi2 and the contact point's angle are small differences (v_x - R w_y): their round-off is relative to the
    # incident contact point's (psi1, the incidence angle), not to themselves (2 ranks, GAMG's one smoothing
    # sweep: psi2 1.5e-7 of itself, 2.9e-8 of psi1)
    scale = {"psi2": abs(a["psi1"]), "rebound_angle_contact": scene.ball.angle}
    for key in FRICTION_KEYS:
        va, vb = np.atleast_1d(np.asarray(a[key], dtype=float)), np.atleast_1d(np.asarray(b[key], dtype=float))
        assert np.abs(vb - va).max() <= 1e-7 * max(np.abs(va).max(), scale.get(key, 0.0)), (key, va, vb)
    names, ha = _csv(full / "history.csv")
    names_b, hb = _csv(copy / "history.csv")
    assert names == names_b and ha.shape == hb.shape
    step = np.rint(ha[:, 0] / a["dt"]).astype(int)
    before = step <= k
    assert np.array_equal(ha[before], hb[before])  # the rows before the checkpoint: from the checkpoint, bitwise
    col = {n: i for i, n in enumerate(names)}
    first = np.flatnonzero(step == k + 1)[0]
    assert hb[first, col["lcp_iterations"]] == ha[first, col["lcp_iterations"]]  # warm-started alike
    for name in ("contact_nodes", "stick_fraction"):
        np.testing.assert_array_equal(hb[:, col[name]], ha[:, col[name]], err_msg=name)
    for name, i in col.items():
        if name not in ITERATION_COLUMNS:
            scale = np.abs(ha[:, i]).max()
            assert np.abs(hb[:, i] - ha[:, i]).max() <= 1e-7 * scale, name
    # the contact patch: the records before the checkpoint bitwise (the monitor's state, stick flags and friction
    # forces included, came back through monitors.json/npz), those after it within the same bound
    pa, pb = np.load(full / "contact_patch.npz"), np.load(copy / "contact_patch.npz")
    assert sorted(pa.files) == sorted(pb.files) and {"stick", "tangential_forces", "peak_stick"} <= set(pa.files)
    rec = pa["steps"] <= k
    assert 0 < rec.sum() < rec.size
    for key in ("steps", "times", "peak_step", "peak_forces", "peak_stick", "peak_tangential_forces"):
        assert np.array_equal(pa[key], pb[key]), key  # the peak (step 103) is before the checkpoint
    np.testing.assert_array_equal(pb["stick"], pa["stick"])
    for key in ("forces", "tangential_forces"):
        assert np.array_equal(pa[key][rec], pb[key][rec]), key
        assert np.abs(pb[key] - pa[key]).max() <= 1e-7 * np.abs(pa[key]).max(), key
