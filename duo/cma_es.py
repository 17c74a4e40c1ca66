"""CMA-ES and Multi-CMA-ES behind DUO's ask/tell contract (pycma).

* :class:`CMAES` — one CMA-ES (Hansen's pycma, ``cma.CMAEvolutionStrategy``)
  on the box [-1, 1]^d: x0 = 0, step size ``sigma0`` (default 0.3),
  population ``popsize``
  (default: the caller's batch, set on the first ``ask``), pycma's
  box handling (``bounds``), restarted from a fresh seeded x0 when pycma's
  own stopping rules fire.
* :class:`MultiCMAES` — the paper's "Multi-CMA-ES": K independent instances
  (default 4) from different seeded starts x0 ~ U(-0.5, 0.5)^d share the
  budget; each ``ask(n)`` hands out candidates instance by instance
  (round-robin over whole generations), each restarts on its own stop
  (Hansen, "The CMA Evolution Strategy: A Tutorial", 2016, on restarts),
  and :meth:`MultiCMAES.solutions` returns every instance's best — several
  solutions, not one.

Choices (ours, written down as the issue asks):

* Batches and generations: the coordinator asks for n candidates at a time;
  candidates are drawn one whole generation at a time from pycma and
  buffered, and a generation is told to pycma as soon as all its values are
  in (values are matched to candidates by position). When a batch needs
  more candidates while an instance's generation is handed out but not yet
  told (a batch that is not a multiple of the population, e.g. D_0), another
  generation is drawn from the same distribution and told after the first:
  a one-generation delay, as in asynchronous CMA-ES. A restart (pycma's
  stopping rules) leaves the stopped strategy's outstanding generations
  untold; their values stay in the data.
* Failed evaluations (NaN): the same rule as DUO's ``impute_min``: the
  generation's failures get the worst successful value of the data so far
  (pycma minimises, so it sees the largest -y), so a region that fails is
  avoided rather than crashing the strategy.
* Exact resume: pycma draws from numpy's global RandomState. Every ``ask``
  installs this optimizer's own RandomState state first and saves it after,
  (and so does every ``tell``), so a run interleaved with other numpy use,
  or saved and resumed, draws exactly the same candidates.
* State without pickle: ``state_dict`` is plain data and numeric arrays
  (what ``torch.load(weights_only=True)`` and JSON+npz hold). Each pycma
  strategy's attributes (mean, sigma, C and its eigendecomposition B, D,
  the evolution paths, the generation and evaluation counters, the sent
  solutions' genotypes, the best solution ...) are written by
  :mod:`contract.statetree`, which rebuilds only pycma classes, resolves
  only the functions of :data:`_FUNCTIONS`, and keeps shared references; the
  options (``es.opts``, whose strings pycma evaluates) are not stored but
  rebuilt from the constructor's arguments (``popsize``, ``seed``, the box),
  so nothing of the file is ever evaluated as code. pycma's keys of the
  solutions in flight (``hash`` of their bytes, salted per process) are
  written as the solutions and hashed again on load, so a resume in another
  process is exact too. numpy's global stream
  is the optimizer's own ``np_state`` (a legacy ``RandomState`` state tuple).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from contract import statetree
from duo.base import Optimizer

SIGMA0 = 0.3

#: pycma's classes may be rebuilt from a state tree (nothing else)
_CLASSES = ("cma.",)
#: the only functions a state tree may name (module-level functions that
#: pycma keeps as attributes)
_FUNCTIONS = frozenset({
    "cma.evolution_strategy:_cc_from_c1",
    "cma.evolution_strategy:_pass",
    "cma.utilities.utils:_pass",
    "numpy.linalg:eigh",
})
#: state format of one strategy (bumped when the layout changes)
STATE_FORMAT = 1


def _options(dim: int, popsize: int, seed: int) -> dict[str, Any]:
    return {"popsize": int(popsize), "bounds": [-1.0, 1.0], "seed": int(seed), "verbose": -9}


def _rekey(tree: Any, fn) -> Any:
    """``tree`` with every mapping key of its dicts and dict-like objects passed
    through ``fn`` (in place)."""
    if isinstance(tree, dict):
        for field in ("$dict", "items"):
            if isinstance(tree.get(field), list):
                tree[field] = [[fn(k), v] for k, v in tree[field]]
        for v in tree.values():
            _rekey(v, fn)
    elif isinstance(tree, list):
        for v in tree:
            _rekey(v, fn)
    return tree


def _encode_es(es, phenos: list[np.ndarray] | None = None) -> dict[str, Any]:
    """A pycma strategy as data: its attributes but the options (rebuilt on load).

    pycma files the solutions it handed out under ``hash(x.tobytes())``,
    which Python salts per process (``PYTHONHASHSEED``): a key is useless in
    another process. So the keys of the handed-out, untold ``phenos`` are
    written as the solutions themselves (``{"$pheno": x}``) and hashed again
    on load, in the process that uses them."""
    opts = es.opts
    tree = statetree.encode(es, classes=_CLASSES, functions=_FUNCTIONS,
                            externals={"opts": opts})
    by_key = {hash(np.ascontiguousarray(x, dtype=np.float64).tobytes()): x
              for x in (phenos or [])}
    _rekey(tree, lambda k: {"$pheno": np.array(by_key[k], dtype=np.float64)}
           if type(k) is int and k in by_key else k)
    return {"format": STATE_FORMAT, "dim": int(es.N), "popsize": int(es.popsize),
            "seed": int(opts["seed"]), "tree": tree}


def _decode_es(state: dict[str, Any]):
    """Inverse of :func:`_encode_es`; the options come from a fresh strategy
    built with the stored arguments (numpy's global stream is left as it was)."""
    import cma

    if state.get("format") != STATE_FORMAT:
        raise ValueError(f"CMA-ES state format {state.get('format')!r}, expected {STATE_FORMAT}")
    saved = np.random.get_state()  # noqa: NPY002 - pycma seeds the global stream
    try:
        fresh = cma.CMAEvolutionStrategy(
            np.zeros(int(state["dim"])), SIGMA0,
            _options(int(state["dim"]), int(state["popsize"]), int(state["seed"])),
        )
    finally:
        np.random.set_state(saved)  # noqa: NPY002
    tree = _rekey(state["tree"], lambda k: hash(
        np.ascontiguousarray(np.asarray(k["$pheno"]), dtype=np.float64).tobytes())
        if isinstance(k, dict) and set(k) == {"$pheno"} else k)
    es = statetree.decode(tree, classes=_CLASSES, functions=_FUNCTIONS,
                          externals={"opts": fresh.opts})
    if not isinstance(es, cma.CMAEvolutionStrategy):
        raise ValueError("CMA-ES state: the tree is not a CMAEvolutionStrategy")
    return es


class _Instance:
    """One CMA-ES and its generations drawn but not yet told to it."""

    def __init__(self, dim: int, popsize: int, x0: np.ndarray, seed: int,
                 sigma0: float = SIGMA0) -> None:
        import cma

        self.es = cma.CMAEvolutionStrategy(x0, sigma0, _options(dim, popsize, int(seed) + 1))
        #: oldest first; each: ``x`` (candidates), ``handed`` (how many were
        #: handed out), ``values`` (told so far, in order), ``dead`` (drawn by
        #: a strategy that has since restarted: collected, told to nobody)
        self.gens: list[dict] = []
        self.restarts = 0


class MultiCMAES(Optimizer):
    """K CMA-ES instances sharing the budget (see the module docstring).

    Args:
        dim: d.
        seed: seeds the starts, pycma's seeds and the numpy stream.
        n_instances: K (1 = plain CMA-ES from x0 = 0).
        popsize: population of each instance; None = the first ``ask``'s n
            divided by K (at least 4). A population smaller than the batch
            hands out several generations drawn from one distribution (the
            delay of the module docstring): for a true population p, ask
            batches of p.
        sigma0: initial step size on [-1, 1] (each instance and restart).
    """

    def __init__(
        self, dim: int, seed: int = 0, n_instances: int = 4, popsize: int | None = None,
        sigma0: float = SIGMA0,
    ) -> None:
        if dim < 1:
            raise ValueError(f"dim must be >= 1, got {dim}")
        if n_instances < 1:
            raise ValueError(f"n_instances must be >= 1, got {n_instances}")
        if popsize is not None and popsize < 2:
            raise ValueError(f"popsize must be >= 2, got {popsize}")
        if not (isinstance(sigma0, (int, float)) and 0.0 < float(sigma0) <= 2.0):
            raise ValueError(f"sigma0 must be in (0, 2] (the box is [-1, 1]), got {sigma0!r}")
        self.sigma0 = float(sigma0)
        self.dim = int(dim)
        self.seed = int(seed)
        self.n_instances = int(n_instances)
        self.popsize = popsize
        self._np_state = np.random.RandomState(self.seed).get_state()
        self._starts = np.random.default_rng([self.seed, 31])
        self._instances: list[_Instance] = []
        self._order: list[int] = []  # instance of each asked, untold candidate
        self._next = 0
        self._u = np.zeros((0, dim))
        self._y = np.zeros(0)

    # -- numpy's global stream, owned by this optimizer ------------------
    def _with_own_stream(self, fn):
        # pycma samples from numpy's global RandomState: own it around each call
        saved = np.random.get_state()  # noqa: NPY002
        np.random.set_state(self._np_state)  # noqa: NPY002
        try:
            return fn()
        finally:
            self._np_state = np.random.get_state()  # noqa: NPY002
            np.random.set_state(saved)  # noqa: NPY002

    def _x0(self, k: int) -> np.ndarray:
        if self.n_instances == 1 and k == 0:
            return np.zeros(self.dim)
        return self._starts.uniform(-0.5, 0.5, self.dim)

    def _make(self, k: int, restarts: int = 0) -> _Instance:
        seed = self.seed * 1000 + k * 37 + restarts
        inst = self._with_own_stream(
            lambda: _Instance(self.dim, self.popsize, self._x0(k), seed, self.sigma0))
        inst.restarts = restarts
        return inst

    def ask(self, n: int) -> np.ndarray:
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"ask: n must be an integer >= 1, got {n!r}")
        if not self._instances:
            if self.popsize is None:
                self.popsize = max(4, int(n) // self.n_instances)
            self._instances = [self._make(k) for k in range(self.n_instances)]
        out: list[np.ndarray] = []
        while len(out) < n:
            k = self._next
            inst = self._instances[k]
            live = [g for g in inst.gens if not g["dead"]]
            if not live or live[-1]["handed"] == len(live[-1]["x"]):
                gen = self._with_own_stream(lambda inst=inst: inst.es.ask())
                x = [np.clip(np.asarray(v, dtype=np.float64), -1, 1) for v in gen]
                inst.gens.append({"x": x, "handed": 0, "values": [], "dead": False})
            g = inst.gens[-1]
            take = min(n - len(out), len(g["x"]) - g["handed"])
            out += g["x"][g["handed"] : g["handed"] + take]
            self._order += [k] * take
            g["handed"] += take
            if g["handed"] == len(g["x"]):
                self._next = (self._next + 1) % self.n_instances
        return np.array(out)

    def tell(self, controls: np.ndarray, values: np.ndarray) -> None:
        u, y = self.check_told(controls, values, self.dim)
        if len(y) > len(self._order):
            raise ValueError(f"tell: {len(y)} values but only {len(self._order)} asked")
        self._u = np.concatenate([self._u, u])
        self._y = np.concatenate([self._y, y])
        for yi in y:
            k = self._order.pop(0)
            inst = self._instances[k]
            # values arrive in the order the candidates were handed out
            g = next(g for g in inst.gens if len(g["values"]) < g["handed"])
            g["values"].append(float(yi))
            while inst.gens and len(inst.gens[0]["values"]) == len(inst.gens[0]["x"]):
                done = inst.gens.pop(0)
                if not done["dead"]:
                    self._tell_generation(k, done)
                inst = self._instances[k]

    def _tell_generation(self, k: int, g: dict) -> None:
        inst = self._instances[k]
        y = np.array(g["values"])
        ok = np.isfinite(self._y)
        worst = float(np.min(self._y[ok])) if ok.any() else 0.0
        y = np.where(np.isfinite(y), y, worst)
        def tell():
            if getattr(inst.es, "_flgtelldone", False):
                # a generation drawn before the previous tell: pycma wants an
                # ask between two tells; its draws are discarded (the delayed
                # generation's candidates are in pycma's archive of sent points)
                inst.es.ask()
            inst.es.tell(g["x"], list(-y))

        self._with_own_stream(tell)
        if self._with_own_stream(inst.es.stop):
            fresh = self._make(k, inst.restarts + 1)
            fresh.gens = [{**h, "dead": True} for h in inst.gens]
            self._instances[k] = fresh

    def best(self) -> tuple[np.ndarray, float]:
        return self.best_told(self._u, self._y)

    def solutions(self) -> list[tuple[np.ndarray, float]]:
        """Each instance's best (x, f) so far (pycma's ``best``; told values)."""
        out = []
        for inst in self._instances:
            b = inst.es.best
            if b.x is not None:
                out.append((np.asarray(b.x, dtype=np.float64).copy(), -float(b.f)))
        return out

    @property
    def data(self) -> tuple[np.ndarray, np.ndarray]:
        return self._u.copy(), self._y.copy()

    def state_dict(self) -> dict[str, Any]:
        """Plain data and arrays only (no pickle; see the module docstring)."""
        return {
            "instances": [
                {
                    "es": _encode_es(inst.es, [x for g in inst.gens for x in g["x"]]),
                    "restarts": int(inst.restarts),
                    "gens": [
                        {"x": np.array(g["x"], dtype=np.float64).reshape(len(g["x"]), self.dim),
                         "handed": int(g["handed"]),
                         "values": np.array(g["values"], dtype=np.float64),
                         "dead": bool(g["dead"])}
                        for g in inst.gens
                    ],
                }
                for inst in self._instances
            ],
            "order": np.array(self._order, dtype=np.int64),
            "next": int(self._next),
            "np_state": {
                "name": str(self._np_state[0]),
                "key": np.asarray(self._np_state[1], dtype=np.uint32).copy(),
                "pos": int(self._np_state[2]),
                "has_gauss": int(self._np_state[3]),
                "cached_gaussian": float(self._np_state[4]),
            },
            "starts": statetree.encode(self._starts.bit_generator.state, classes=()),
            "popsize": None if self.popsize is None else int(self.popsize),
            "sigma0": float(self.sigma0),
            "u": self._u.copy(),
            "y": self._y.copy(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if "blob" in state:
            raise ValueError(
                "this CMA-ES state holds a pickle (an older checkpoint); it is not loaded. "
                "Start a new run, or resume it with the code that wrote it"
            )
        instances = []
        for item in state["instances"]:
            inst = _Instance.__new__(_Instance)
            inst.es = _decode_es(item["es"])
            inst.restarts = int(item["restarts"])
            inst.gens = [
                {"x": [np.array(v, dtype=np.float64) for v in np.asarray(g["x"])],
                 "handed": int(g["handed"]),
                 "values": [float(v) for v in np.asarray(g["values"])],
                 "dead": bool(g["dead"])}
                for g in item["gens"]
            ]
            instances.append(inst)
        self._instances = instances
        self._order = [int(k) for k in np.asarray(state["order"])]
        self._next = int(state["next"])
        ns = state["np_state"]
        self._np_state = (str(ns["name"]), np.asarray(ns["key"], dtype=np.uint32).copy(),
                          int(ns["pos"]), int(ns["has_gauss"]), float(ns["cached_gaussian"]))
        self._starts.bit_generator.state = statetree.decode(state["starts"], classes=())
        self.popsize = None if state["popsize"] is None else int(state["popsize"])
        self.sigma0 = float(state.get("sigma0", SIGMA0))  # states before the option: 0.3
        self._u = np.asarray(state["u"], dtype=np.float64)
        self._y = np.asarray(state["y"], dtype=np.float64)


class CMAES(MultiCMAES):
    """Plain CMA-ES: one instance from x0 = 0 (population = the first batch by default)."""

    def __init__(
        self, dim: int, seed: int = 0, popsize: int | None = None, sigma0: float = SIGMA0
    ) -> None:
        super().__init__(dim, seed=seed, n_instances=1, popsize=popsize, sigma0=sigma0)
