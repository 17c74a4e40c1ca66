"""The simulator's elementary functions give the C library's bits on every CPU.

numpy's ``exp``, ``log``, ``arccos``, ``arctan2`` and ``power`` loops differ
from the C library in the last bit on CPUs with AVX-512 (sim/_libm.py), and
the robot's dynamics amplify that to ~1e-3 in f. So (1) ``sim._libm`` must be
the C library's functions, elementwise, with numpy's broadcasting, and (2)
no simulator code outside jitted kernels may call numpy's versions. (3)
``tests/coordinator/test_coord_models.py`` checks the consequence end to end:
the shipped model's best control, trained on another machine, evaluates here
to the value its run stored.
"""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from sim import _libm

SIM = Path(__file__).resolve().parents[2] / "sim"
#: numpy functions whose loops are CPU-dispatched and not the C library's on
#: every CPU (measured: exp, log, arccos, arctan2, power; the rest by kind)
FORBIDDEN = {
    "exp", "exp2", "expm1", "log", "log2", "log10", "log1p", "power", "float_power",
    "arccos", "arcsin", "arctan", "arctan2", "tan", "tanh", "sinh", "cosh", "cbrt",
}
JIT_DECORATORS = {"njit", "jit", "vectorize", "guvectorize"}


@pytest.mark.parametrize(
    "name, ref, args",
    [
        ("exp", math.exp, (np.linspace(-30.0, 30.0, 20001),)),
        ("log", math.log, (np.geomspace(1e-12, 1e12, 20001),)),
        ("arccos", math.acos, (np.linspace(-1.0, 1.0, 20001),)),
        ("arctan2", math.atan2, (np.linspace(-3.0, 3.0, 20001), np.linspace(2.0, -4.0, 20001))),
        ("power", math.pow, (np.linspace(0.0, 5.0, 20001), np.full(20001, 8.0))),
    ],
)
def test_each_function_is_the_c_librarys_elementwise(name, ref, args):
    got = getattr(_libm, name)(*args)
    want = np.array([ref(*v) for v in zip(*args, strict=True)])
    assert got.dtype == np.float64 and got.shape == args[0].shape
    np.testing.assert_array_equal(got, want)


def test_they_broadcast_and_take_scalars_like_numpy():
    assert _libm.exp(0.0) == 1.0 and np.ndim(_libm.exp(0.5)) == 0
    a = _libm.arctan2(np.ones((3, 1)), np.array([1.0, -1.0]))
    assert a.shape == (3, 2) and a[0, 0] == math.atan2(1.0, 1.0)
    assert math.isnan(_libm.arccos(1.5))
    assert _libm.power(2.0, np.array([3.0, 0.5]))[0] == 8.0


def _numpy_alias(tree: ast.Module) -> set[str]:
    names = {a.asname or a.name for node in ast.walk(tree) if isinstance(node, ast.Import)
             for a in node.names if a.name == "numpy"}
    return names


def _decorator_name(d: ast.expr) -> str:
    d = d.func if isinstance(d, ast.Call) else d
    return d.attr if isinstance(d, ast.Attribute) else getattr(d, "id", "")


def _forbidden_calls(path: Path, root: Path = SIM.parent) -> list[str]:
    tree = ast.parse(path.read_text())
    aliases = _numpy_alias(tree)
    found = []

    def visit(node, jitted):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            decorators = {_decorator_name(d) for d in node.decorator_list}
            jitted = jitted or bool(decorators & JIT_DECORATORS)
        if (
            not jitted
            and isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and isinstance(node.func.value, ast.Name)
            and node.func.value.id in aliases
            and node.func.attr in FORBIDDEN
        ):
            found.append(f"{path.relative_to(root)}:{node.lineno}: np.{node.func.attr}")
        for child in ast.iter_child_nodes(node):
            visit(child, jitted)

    visit(tree, False)
    return found


def test_no_simulator_code_outside_kernels_calls_numpys_dispatched_functions():
    found = [hit for path in sorted(SIM.rglob("*.py")) for hit in _forbidden_calls(path)]
    why = "use sim._libm instead of numpy's (sim/_libm.py says why):\n"
    assert not found, why + "\n".join(found)


def test_the_source_check_finds_a_call(tmp_path):
    """The check above can fail: a numpy exp outside a kernel is found, one inside is not."""
    probe = tmp_path / "probe.py"
    probe.write_text(
        "import numpy as xp\nfrom numba import njit\n\n"
        "def f(x):\n    return xp.exp(x)\n\n"
        "@njit(cache=False)\ndef g(x):\n    return xp.exp(x)\n"
    )
    assert _forbidden_calls(probe, tmp_path) == ["probe.py:5: np.exp"]
