"""The manual's generated pages: written into ``docs/_generated/`` when a build starts, and
included by the hand-written pages.

- the scene schema (every value of a scene: default, unit, limits, meaning) and the paper's model
  parameters, from ``lfa_sim.config.schema``;
- the device's states, parameters, commands and channels, from ``lfa_sim.device.tables``;
- each benchmark's tables, from the JSON it printed (``docs/benchmarks/NAME.json``), with the
  versions and the machine it ran on; and the README's headline ratios from the same files.

The functions are plain (text in, text out), so that the tests can check what the reference holds
without building the manual.
"""

from __future__ import annotations

import json
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1]
BENCHMARKS = DOCS / "benchmarks"
GENERATED = DOCS / "_generated"


# -- small helpers ----------------------------------------------------------------------------------


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def table(header: list[str], rows: list[list]) -> str:
    """A markdown (MyST) table."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(out) + "\n"


def _g(x, digits=3) -> str:
    if x is None:
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return f"{x:,}".replace(",", " ")
    if x == 0:
        return "0"
    return f"{x:.{digits}g}"


def _times(x) -> str:
    return f"{x:.0f}×" if x >= 10 else f"{x:.2g}×"


def _ms(s) -> str:
    return f"{s * 1e3:.3g} ms"


def _unit(q) -> str:
    return q.units if q.units not in ("",) else "–"


def _default(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"' if v else '""'
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


# -- the scene schema and the model's parameters ---------------------------------------------------


def schema_markdown() -> str:
    from lfa_sim.config import schema

    out = []
    for section in schema.SECTIONS:
        values = [v for v in schema.VALUES.values() if v.section == section.name]
        if not values:
            continue
        out.append(f"### `[{section.name}]`\n")
        applies = (
            ", ".join(section.applies) if isinstance(section.applies, (tuple, list)) else section.applies
        )
        if applies:
            out.append(f"Applies to: {applies}.\n")
        rows = [
            [
                f"`{v.key}`",
                f"`{_default(v.default)}`",
                _unit(v.quantity),
                v.quantity.expected(),
                v.quantity.help,
            ]
            for v in values
        ]
        out.append(table(["key", "default", "unit", "allowed", "meaning"], rows))
    return "\n".join(out)


def model_markdown() -> str:
    from lfa_sim.config import schema

    rows = [
        [f"`{name}`", f"`{_default(v.default)}`", _unit(v.quantity), v.quantity.expected(), v.quantity.help]
        for name, v in schema.MODEL.items()
    ]
    return table(["name", "default", "unit", "allowed", "meaning"], rows)


# -- the device --------------------------------------------------------------------------------------


def device_markdown() -> str:
    from lfa_sim.device import tables

    out = ["### States\n", ", ".join(f"`{s}`" for s in tables.STATES) + "\n"]
    out.append("### Parameters\n")
    rows = []
    for name, p in tables.PARAMETERS.items():
        q = p.quantity
        allowed = q.expected() if not p.readonly else "read-only"
        rows.append([f"`{name}`", _unit(q), allowed, f"`{p.source}`" if p.source else "–", q.help])
    out.append(table(["parameter", "unit", "a change takes", "source", "meaning"], rows))
    out.append("### Commands\n")
    rows = []
    for name, c in tables.COMMANDS.items():
        args = "; ".join(f"`{a}` ({q.expected()})" for a, q in c.args.items()) or "–"
        rows.append([f"`{name}`", ", ".join(c.states), args, c.help])
    out.append(table(["command", "allowed in", "arguments", "what it does"], rows))
    out.append("### Channels of a data block\n")
    rows = [[f"`{c.name}`", c.units, c.help] for c in tables.PUBLISHED]
    out.append(table(["channel", "unit", "meaning"], rows))
    return "\n".join(out)


def faults_markdown() -> str:
    """The kinds of fault on demand (``do inject``), from lfa_sim.engine.faults.KINDS."""
    from lfa_sim.engine import faults

    rows = []
    for name, k in faults.KINDS.items():
        size = f"{_default(k.default_size)} {_unit(k.size)}; {k.size.expected()}"
        params = "; ".join(f"`{p}` ({q.expected()}, default {_default(d)})" for p, (q, d) in k.params.items())
        rows.append([f"`{name}`", k.group, k.help, size, params or "–", k.shows])
    header = ["kind", "group", "what happens", "size (default; allowed)", "parameters", "where it shows"]
    return table(header, rows)


# -- the benchmarks ---------------------------------------------------------------------------------


def load(name: str) -> dict:
    return json.loads((BENCHMARKS / f"{name}.json").read_text())


def environment(d: dict) -> str:
    e = d.get("environment", {})
    if not e:
        return "*(the versions and the machine are not recorded in this file)*\n"
    versions = ", ".join(
        f"{k} {e[k]}" for k in ("lfa_sim", "python", "numpy", "scipy", "numba", "llvmlite") if k in e
    )
    return (
        f"*Measured with {versions}; {e.get('cpu', '?')}, {e.get('cores', '?')} cores, {e.get('os', '?')}.*\n"
    )


def bench_work_precision(d: dict) -> str:
    rows = []
    for scene, by_tol in d["per_scene"].items():
        for tol, r in by_tol.items():
            rows.append(
                [
                    scene,
                    tol,
                    f"{r['lfa_sim_s']:.2g}",
                    f"{r['scipy_s']:.3g}",
                    _times(r["speedup"]),
                    _times(r["bound"]),
                    f"{r['over_floor']:.2g}",
                ]
            )
    out = table(
        ["scene", "error", "lfa-sim (s)", "fastest scipy (s)", "speed-up", "bound", "over the floor"], rows
    )
    worst = d["speedup_at_error_where_reachable"]
    out += (
        "\nThe smallest speed-up over the scenes whose bound leaves room for the target: "
        + ", ".join(f"{_times(v)} at {k}" for k, v in worst.items())
        + ".\n"
    )
    return out


def bench_realtime(d: dict) -> str:
    a, b = d["against_lsoda"], d["breakdown"]
    rows = [
        [
            "simulated time",
            f"{d['simulated_seconds']:g} s of `{d['scene']}`, sliding throughout: {_g(d['slid_throughout'])}",
        ],
        [
            "real-time factor (median, range over 60 s chunks)",
            f"{d['realtime_factor_median']:.0f}× "
            f"({d['realtime_factor_min']:.0f}–{d['realtime_factor_max']:.0f}×)",
        ],
        ["contact steps per sample", f"{d['steps_per_sample']:.3g}"],
        [
            "20 s of the instrument against a scipy LSODA script on the bare Eq. (26)",
            f"**{a['ratio']:.2g}×** faster ({a['ratio_range'][0]:.2g}–{a['ratio_range'][1]:.2g}×): "
            f"{a['instrument_s']:.3g} s against {a['lsoda_s']:.3g} s",
        ],
        [
            "one tick",
            f"{a['ns_per_tick']:.0f} ns; in stick-slip, recorded tick by tick: "
            f"{b['tick_loop_ns_per_tick']:.0f} ns",
        ],
        [
            "of which",
            f"the contact stepper {b['contact_ns_per_tick']:.0f} ns, the rest of the loop "
            f"{b['rest_of_loop_ns_per_tick']:.0f} ns, "
            f"the heads' noise {b['noise_in_loop_ns_per_tick']:.0f} ns",
        ],
        [
            "stick / slip",
            f"{b['stick']['fraction']:.0%} at {b['stick']['steps_per_sample']:.3g} steps per sample / "
            f"{b['slip']['fraction']:.0%} at {b['slip']['steps_per_sample']:.3g} steps and "
            f"{b['slip']['rejected_per_sample']:.2g} rejected per sample",
        ],
        [
            "Python memory, first and last chunk",
            f"{d['python_memory_first_chunk_bytes'] / 1e6:.3g} MB, "
            f"{d['python_memory_last_chunk_bytes'] / 1e6:.3g} MB",
        ],
        ["compile (once, from an empty cache)", f"{d['compile_seconds']:.3g} s"],
    ]
    return table(["measure", "result"], rows)


def bench_cold_start(d: dict) -> str:
    rows = [[r["what"], f"{r['cold_s']:.3g} s", f"{r['warm_s']:.3g} s"] for r in d["entries"].values()]
    return table(["entry", "empty kernel cache", "warm cache"], rows)


def bench_velocity_step(d: dict) -> str:
    rows = []
    for law, c in d["cases"].items():
        for t in d["targets"]:
            key = f"{t:g}"
            s = {m: c["seconds_at_error"][m].get(key) for m in ("lfa-sim", "DOP853", "LSODA")}
            rows.append(
                [
                    law,
                    key,
                    *(_ms(x) if x else "–" for x in s.values()),
                    _times(c["speedup"]["DOP853"][key]),
                    _times(c["speedup"]["LSODA"][key]),
                ]
            )
    return table(
        ["law", "error in μ", "lfa-sim", "scipy DOP853", "scipy LSODA", "over DOP853", "over LSODA"], rows
    )


def bench_sweep(d: dict) -> str:
    rows = [
        [
            w,
            f"{r['points_per_s']:.3g}",
            f"{r['wall_s']:.3g}",
            f"{r['compute_per_point_s']:.2g}",
            f"{r['overhead_per_task_s'] * 1e3:.2g} ms",
            _g(r["same_numbers_as_1_worker"]),
        ]
        for w, r in d["workers"].items()
    ]
    out = table(
        ["workers", "points/s", "wall (s)", "compute per point (s)", "overhead per task", "same numbers"],
        rows,
    )
    return out + (
        f"\nScaling efficiency on 2 workers: {d['scaling_efficiency']:.0%} ({d['points']} points of "
        f"{d['duration_s']:g} s of fig6 each).\n"
    )


def bench_idle(d: dict) -> str:
    rows = [
        [
            f"`--speed {speed}`",
            f"{r['cpu_fraction_of_a_core']:.1%}",
            f"{r['instrument_seconds_per_wall_second']:.3g} s per s",
        ]
        for speed, r in d["paces"].items()
    ]
    return table(["pace, nobody connected", "server CPU (of one core)", "instrument clock"], rows) + (
        f"\nOver {d['seconds']:g} s of wall time per pace.\n"
    )


def bench_interface(d: dict) -> str:
    rt = d["round_trip_ms"]
    rows = [
        [
            "command round trip while streaming",
            f"p50 {rt['p50']:.2f} ms, p99 {rt['p99']:.2f} ms ({_g(rt['n'])} pings)",
        ]
    ]
    for name, s in d["subscribers"].items():
        rows.append(
            [
                name,
                f"{_g(s['received'])} blocks, {_g(s['gaps'])} gaps; "
                f"received + gaps = span: {_g(s['consistent'])}",
            ]
        )
    rows.append(["server CPU", f"{d['server_cpu_fraction']:.1%} of one core"])
    return table(["measure", "result"], rows) + f"\nOver {d['seconds']:.0f} s of fig6 sliding at real time.\n"


def bench_secop(d: dict) -> str:
    rows = [
        ["update lines to one activated client, real time", f"{d['lines_per_s_realtime']:.0f} per s"],
        ["the same at `--speed max`", f"{d['lines_per_s_max']:.0f} per s"],
        [
            f"real-time factor at max with {d['clients']} activated clients, over none",
            f"{d['ratio_median']:.2f} (median of {d['rounds']} rounds, "
            f"{d['ratio_range'][0]:.2f}–{d['ratio_range'][1]:.2f})",
        ],
        ["clients dropped", _g(d["clients_dropped"])],
    ]
    return table(["measure", "result"], rows)


def bench_abuse(d: dict) -> str:
    rows = []
    for r in d["rows"]:
        rows.append(
            [
                f"{r['attack']} ({r['what']})",
                _g(r["sent"]),
                _g(r["server_alive"]),
                f"{r['rss_before_MB']:.0f} / {r['rss_after_MB']:.0f}",
                f"{r['bystander_p50_ms']:.2f} / {r['bystander_p99_ms']:.2f}",
                _g(r["blocks_missed"]),
            ]
        )
    e = d["echo_floor"]
    rows.append(
        [
            "the host alone (a ZeroMQ echo while the attackers spin)",
            "–",
            "–",
            "–",
            f"{e['p50_ms']:.2f} / {e['p99_ms']:.2f}",
            "–",
        ]
    )
    return table(
        [
            "attack",
            "sent",
            "server alive",
            "RSS MB before / after",
            "controller p50 / p99 ms",
            "blocks missed",
        ],
        rows,
    ) + (
        f"\n{d['attackers']} attackers, {d['seconds_per_attack']:g} s per attack, "
        f"placement `{d['placement']}`.\n"
    )


def bench_instrument_boundary(d: dict) -> str:
    rows = [
        [
            f"{r['loop_gain_m_per_N']:g}",
            f"{r['drive_speed_m_s'] * 1e6:g}",
            f"{r['predicted_N'] * 1e3:.4g}",
            f"{r['simulated_N'] * 1e3:.4g}",
            f"{r['difference']:+.1%}",
        ]
        for r in d["rows"]
    ]
    return table(
        ["loop gain (m/N)", "v_s (µm/s)", "predicted F_n (mN)", "simulated F_n (mN)", "difference"], rows
    ) + (f"\nSimulated runs of {d['seconds']:g} s; the largest difference {d['largest_difference']:.1%}.\n")


RENDER = {
    "work-precision": bench_work_precision,
    "realtime": bench_realtime,
    "cold-start": bench_cold_start,
    "velocity-step": bench_velocity_step,
    "sweep": bench_sweep,
    "idle": bench_idle,
    "interface": bench_interface,
    "secop": bench_secop,
    "abuse": bench_abuse,
    "instrument-boundary": bench_instrument_boundary,
}


def bench_markdown(name: str) -> str:
    d = load(name)
    return RENDER[name](d) + "\n" + environment(d)


def headlines() -> list[list[str]]:
    """The README's one table: what is compared, the headline ratio, the page it comes from."""
    wp, rt, vs = load("work-precision"), load("realtime"), load("velocity-step")
    cases = vs["cases"].values()
    reachable = wp["speedup_at_error_where_reachable"]
    lo = min(reachable.values())
    stick = [by["1e-5"]["over_floor"] for name, by in wp["per_scene"].items() if name == "true stick"]
    rows = [
        [
            "trajectories against the fastest scipy method at equal error (1e-3 to 1e-7; true stick apart)",
            f"{_times(lo)} or more",
            "work-precision",
        ],
        [
            "the instrument at 10 kHz (noise, loop, DAQ) against a scipy script on the contact alone",
            _times(rt["against_lsoda"]["ratio"]),
            "realtime",
        ],
        [
            "the instrument against the wall clock",
            f"{rt['realtime_factor_median']:.0f}× real time",
            "realtime",
        ],
        [
            "rate-and-state velocity steps against scipy (LSODA, 1e-6 to 1e-10)",
            f"{_times(min(c['speedup']['LSODA'][f'{t:g}'] for c in cases for t in vs['targets']))} or more",
            "velocity-step",
        ],
    ]
    if stick:
        rows.insert(
            1,
            [
                "true stick: lfa-sim's time over the time to write its output",
                _times(stick[0]),
                "work-precision",
            ],
        )
    return rows


def headline_markdown() -> str:
    return table(["measure", "ratio", "from"], [[a, b, f"`bench {c}`"] for a, b, c in headlines()])


# -- the build -------------------------------------------------------------------------------------


def pages() -> dict[str, str]:
    out = {
        "scene-schema.md": schema_markdown(),
        "model-parameters.md": model_markdown(),
        "device.md": device_markdown(),
        "faults.md": faults_markdown(),
        "headlines.md": headline_markdown(),
    }
    for name in RENDER:
        if (BENCHMARKS / f"{name}.json").exists():
            out[f"bench-{name}.md"] = bench_markdown(name)
    return out


def write(app=None) -> None:
    GENERATED.mkdir(exist_ok=True)
    for name, text in pages().items():
        path = GENERATED / name
        if not path.exists() or path.read_text() != text:
            path.write_text(text)


def setup(app):
    app.connect("builder-inited", write)
    return {"version": "1", "parallel_read_safe": True}


def rewrite_readme(path: Path = DOCS.parent / "README.md") -> bool:
    """The README's headline table rendered anew from the benchmark files; True if it changed."""
    text = path.read_text()
    start = text.index("| measure | ratio | from |")
    end = text.index("\n\n", start) + 1
    new = text[:start] + headline_markdown() + text[end:]
    path.write_text(new)
    return new != text


if __name__ == "__main__":  # python docs/_ext/lfa_docs.py: the README's table from docs/benchmarks
    import sys

    sys.path.insert(0, str(DOCS.parent))
    print("README.md: headline table", "rendered anew" if rewrite_readme() else "unchanged")
