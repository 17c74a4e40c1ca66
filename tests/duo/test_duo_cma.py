"""CMA-ES and Multi-CMA-ES behind the ask/tell contract (duo.cma_es)."""

import pickle

import numpy as np
import pytest

from duo import make_benchmark
from duo.cma_es import CMAES, MultiCMAES
from duo.random_search import RandomSearch

DIM = 20


def _drive(opt, f, batches, n, kill_at=None):
    for b in range(batches):
        if kill_at is not None and b == kill_at:
            state = pickle.loads(pickle.dumps(opt.state_dict()))
            fresh = type(opt).__new__(type(opt))
            fresh.__init__(**opt._init_args)
            fresh.load_state_dict(state)
            opt = fresh
        u = opt.ask(n)
        assert u.shape == (n, DIM) and np.all(np.abs(u) <= 1)
        opt.tell(u, f.evaluate(u).values)
    return opt


def _make(cls, **kw):
    opt = cls(DIM, **kw)
    opt._init_args = {"dim": DIM, **kw}
    return opt


@pytest.mark.parametrize("cls, kw", [(CMAES, {"seed": 3}), (MultiCMAES, {"seed": 3})])
def test_exact_resume_and_own_random_stream(cls, kw):
    f = make_benchmark("ackley_sr", DIM, seed=0)
    a = _drive(_make(cls, **kw), f, 6, 40)
    np.random.seed(123)  # noqa: NPY002 (other numpy use in between must not change the draws)
    b = _drive(_make(cls, **kw), f, 6, 40, kill_at=3)
    np.testing.assert_array_equal(a.data[0], b.data[0])
    np.testing.assert_array_equal(a.data[1], b.data[1])


def test_multi_cma_returns_distinct_solutions_and_failures_are_handled():
    f = make_benchmark("rastrigin_sr", DIM, seed=1)
    opt = _make(MultiCMAES, seed=0, n_instances=4)
    for _ in range(8):
        u = opt.ask(40)
        y = f.evaluate(u).values
        y[::7] = np.nan  # some failed evaluations
        opt.tell(u, y)
    sols = opt.solutions()
    assert len(sols) == 4
    xs = np.array([x for x, _ in sols])
    d = np.linalg.norm(xs[:, None] - xs[None], axis=-1)[np.triu_indices(4, 1)]
    assert d.min() > 0.5  # four different starts, four different solutions
    assert np.isfinite(opt.best()[1])


def test_cma_beats_random_search_on_shifted_ackley():
    gains = []
    for seed in range(3):
        f = make_benchmark("ackley_sr", DIM, seed=seed)
        opt = _drive(_make(CMAES, seed=seed), f, 6, 50)
        rs = RandomSearch(DIM, seed=seed)
        u = rs.ask(300)
        rs.tell(u, f.evaluate(u).values)
        gains.append(opt.best()[1] - rs.best()[1])
    assert min(gains) > 0.5, gains


def test_batches_that_are_not_generations():
    """Batches of 10 then 8 against a population of 8: a second generation is
    drawn while the first awaits its values; everything is told in order."""
    f = make_benchmark("ackley_sr", DIM, seed=0)
    opt = _make(CMAES, seed=0, popsize=8)
    for n in (10, 8, 8, 3, 13):
        u = opt.ask(n)
        opt.tell(u, f.evaluate(u).values)
    assert len(opt.data[1]) == 42
    es = opt._instances[0].es
    assert es.countiter == 5  # 40 of the 42 values told as 5 whole generations


@pytest.mark.parametrize("cls,kw", [(CMAES, {}), (MultiCMAES, {"n_instances": 3})])
def test_checkpoints_hold_no_pickle_and_resume_exactly(tmp_path, cls, kw):
    """The state is data (no pickled pycma object: the old state_dict's
    ``blob`` bytes fail assert_plain_data), the checkpoint file's container
    names only torch's rebuild functions, it loads weights-only, and the
    restored optimizer asks what the original asks."""
    import torch
    from support.no_pickle import assert_plain_data, foreign_globals, pickle_globals

    from coordinator.checkpoint import load_checkpoint, save_checkpoint

    f = make_benchmark("rastrigin", DIM)
    opt = _drive(_make(cls, seed=2, **kw), f, 4, 10)
    opt.ask(6)  # a generation handed out, not told: the PROPOSED case
    state = opt.state_dict()
    assert_plain_data(state)
    record = save_checkpoint(tmp_path, "r", 1, "PROPOSED", "cma", state)
    assert not foreign_globals(pickle_globals(tmp_path / record.path))
    torch.load(tmp_path / record.path, weights_only=True)
    fresh = _make(cls, seed=2, **kw)
    fresh.load_state_dict(load_checkpoint(tmp_path, record))
    for n in (6, 9, 10):
        u = opt.ask(n)
        np.testing.assert_array_equal(fresh.ask(n), u)
        y = f.evaluate(u).values
        opt.tell(u, y)
        fresh.tell(u, y)


def test_a_tampered_state_tree_is_refused_before_anything_runs():
    """Classes outside pycma, unlisted functions and pickle blobs are refused."""
    from contract.statetree import StateTreeError

    opt = _make(CMAES, seed=0)
    opt.ask(8)
    state = opt.state_dict()
    tree = state["instances"][0]["es"]["tree"]
    evil = dict(state)
    evil["instances"] = [{**state["instances"][0],
                          "es": {**state["instances"][0]["es"],
                                 "tree": {**tree, "$obj": "os:_wrap_close"}}}]
    with pytest.raises(StateTreeError, match="not allowed"):
        _make(CMAES, seed=0).load_state_dict(evil)
    evil["instances"][0]["es"]["tree"] = {"$fn": "os:system"}
    with pytest.raises(StateTreeError, match="allowlist"):
        _make(CMAES, seed=0).load_state_dict(evil)
    with pytest.raises(ValueError, match="holds a pickle"):
        _make(CMAES, seed=0).load_state_dict({"blob": pickle.dumps(1), "u": 0, "y": 0})


_XPROC = """
import sys, numpy as np, torch, warnings
warnings.simplefilter("ignore")
from duo.cma_es import CMAES
from coordinator.checkpoint import _to_safe, _from_safe
f = lambda u: -np.sum((u - 0.3) ** 2, 1)
mode, folder = sys.argv[1], sys.argv[2]
if mode == "save":
    opt = CMAES(6, seed=1)
    for _ in range(3):
        u = opt.ask(10); opt.tell(u, f(u))
    u = opt.ask(10)
    torch.save(_to_safe(opt.state_dict()), folder + "/state.pt")
else:
    opt = CMAES(6, seed=1)
    opt.load_state_dict(_from_safe(torch.load(folder + "/state.pt", weights_only=True)))
    u = np.array(opt._instances[0].gens[-1]["x"])
out = []
for _ in range(3):
    opt.tell(u, f(u)); u = opt.ask(10); out.append(u)
np.save(folder + "/" + mode + ".npy", np.stack(out))
"""


def test_a_checkpoint_resumes_exactly_in_another_process(tmp_path):
    """pycma files handed-out solutions under hash(bytes), which Python salts
    per process; a resumed run is another process. Saved under one
    PYTHONHASHSEED, resumed under another, the asks equal the original's.
    Failed with the keys stored as they are (the old pickled state too):
    pycma then misses the genotypes of the generation in flight."""
    import os
    import subprocess
    import sys

    from support.coord_support import subprocess_env

    for mode, seed in (("save", "1"), ("load", "2")):
        env = {**subprocess_env(), "PYTHONHASHSEED": seed}
        subprocess.run([sys.executable, "-c", _XPROC, mode, str(tmp_path)], env=env,
                       check=True, timeout=300, cwd=os.getcwd())
    np.testing.assert_array_equal(np.load(tmp_path / "load.npy"), np.load(tmp_path / "save.npy"))


def test_sigma0_sets_the_first_generations_spread_and_survives_a_resume():
    """``sigma0`` is the first generation's per-coordinate standard deviation
    around x0 = 0 (before the box clip, which 0.05 never reaches), it is kept
    in the state, and bad values are refused. Fails if the option is ignored
    (the module's 0.3 would give a spread six times larger) or not stored
    (the resumed strategy's restarts would use 0.3)."""
    es = CMAES(200, seed=3, popsize=50, sigma0=0.05)
    x = es.ask(50)
    assert np.std(x) == pytest.approx(0.05, rel=0.05)
    state = es.state_dict()
    assert state["sigma0"] == 0.05
    again = CMAES(200, seed=3)
    again.load_state_dict(state)
    assert again.sigma0 == 0.05
    for bad in (0.0, -0.1, 2.5, float("nan")):
        with pytest.raises(ValueError, match="sigma0"):
            CMAES(10, sigma0=bad)
