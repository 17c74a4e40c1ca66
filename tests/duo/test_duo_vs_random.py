"""DUO beats random search at an equal evaluation budget on Ackley and Rastrigin, d = 20.

Budget: 6 iterations of I = 50 (the first is DUO's uniform D_0) = 300
evaluations; random search draws 300 uniform controls. The margins are in
objective units of the negated functions (optimum 0). Measured while writing
(seeds 0-2, ``test`` preset): Ackley DUO -16.0..-16.4 vs random -19.6..-20.2,
Rastrigin DUO -164..-195 vs random -233..-265.
"""

import numpy as np
import pytest

from duo import DUO, DUOConfig, make_benchmark
from duo.random_search import RandomSearch

DIM = 20
#: required lead of DUO's best over random search's best
MARGIN = {"ackley": 2.0, "rastrigin": 25.0}


def best_of_both(name, seed, iters, batch, preset="test"):
    f = make_benchmark(name, DIM)
    opt = DUO(DUOConfig.preset(preset, dim=DIM, seed=seed))
    for _ in range(iters):
        u = opt.ask(batch)
        opt.tell(u, f.evaluate(u).values)
    rs = RandomSearch(DIM, seed=seed)
    u = rs.ask(iters * batch)
    rs.tell(u, f.evaluate(u).values)
    assert len(opt.data[1]) == len(u)  # equal budget
    return opt.best()[1], rs.best()[1]


@pytest.mark.timeout(300)
@pytest.mark.parametrize("name", ["ackley", "rastrigin"])
def test_duo_beats_random_search(name):
    for seed in (0, 1):
        duo_best, rs_best = best_of_both(name, seed, iters=6, batch=50)
        assert duo_best > rs_best + MARGIN[name], (seed, duo_best, rs_best)


@pytest.mark.slow
@pytest.mark.timeout(3600)
@pytest.mark.parametrize("name", ["ackley", "rastrigin"])
def test_duo_beats_random_search_many_seeds(name):
    gaps = []
    for seed in range(5):
        duo_best, rs_best = best_of_both(name, seed, iters=10, batch=100)
        assert duo_best > rs_best + MARGIN[name], (seed, duo_best, rs_best)
        gaps.append(duo_best - rs_best)
    assert np.mean(gaps) > 1.5 * MARGIN[name]
