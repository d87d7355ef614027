"""Named slots, never bare indices: the compiled rooms index packed vectors by their names."""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
ROOMS = ("lfa_sim/engine", "lfa_sim/instrument", "lfa_sim/numerics", "lfa_sim/physics")
#: the packed vectors: settings and states whose slots have names (the kernel vector ``p``/``k``,
#: each component's settings and state, the engine's, the stepper's caches and counters)
PACKED = {
    "p", "k", "pv", "cp", "sp", "st", "hv", "kn", "dq", "es", "md", "ctl", "stg", "pz", "filt",
    "wc", "jstate", "stats", "carry", "misc", "state",
}  # fmt: skip


def constant_index(node) -> bool:
    """An index made of number literals only: ``3``, ``-1``, ``2 + 1`` (a tuple if any part is)."""
    if isinstance(node, ast.Tuple):
        return any(constant_index(e) for e in node.elts)
    if isinstance(node, ast.Constant):
        return isinstance(node.value, int)
    if isinstance(node, ast.UnaryOp):
        return constant_index(node.operand)
    if isinstance(node, ast.BinOp):
        return constant_index(node.left) and constant_index(node.right)
    return False


def bare_subscripts():
    for room in ROOMS:
        for path in sorted((ROOT / room).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if (
                    isinstance(node, ast.Subscript)
                    and isinstance(node.value, ast.Name)
                    and node.value.id in PACKED
                    and constant_index(node.slice)
                ):
                    yield f"{path.relative_to(ROOT)}:{node.lineno}: {ast.unparse(node)}"


def test_no_packed_vector_is_indexed_by_a_bare_number():
    bad = list(bare_subscripts())
    assert not bad, "index these by their slot names:\n" + "\n".join(bad)


def test_the_check_sees_a_bare_index():
    tree = ast.parse("pv[3] + p[I_VS] + y[0]")
    found = [
        ast.unparse(n)
        for n in ast.walk(tree)
        if isinstance(n, ast.Subscript) and n.value.id in PACKED and constant_index(n.slice)
    ]
    assert found == ["pv[3]"]


def test_the_tick_loop_takes_the_fields_of_its_named_tuples_in_order():
    import inspect

    from lfa_sim.engine import ticks

    params = list(inspect.signature(ticks.ticks.py_func).parameters)
    fields = [*ticks.State._fields, *ticks.Settings._fields, *ticks.Work._fields, *ticks.Noise._fields]
    assert params == ["n", *fields, "out"]
