"""The benchmarks: ``bench work-precision``, ``realtime``, ``interface``, ``abuse``, ``idle``,
``secop``, ``sweep``, ``velocity-step``."""

from __future__ import annotations

import statistics

from .common import Parser, add_json, emit, log_for, positive


def environment() -> dict:
    """The versions and the machine (:func:`lfa_sim.bench.machine.environment`); the bench
    package is imported only by a bench command, not by every command's start."""
    from ..bench.machine import environment as env

    return env()


def describe(env: dict) -> str:
    from ..bench.machine import describe as text

    return text(env)


def cmd_bench_realtime(args) -> int:
    from .. import bench

    env = environment()

    duration = positive("--duration", args.duration, "s")
    log = log_for(args)
    res = bench.realtime(args.scene, duration, min(60.0, duration), progress=log)
    res["against_lsoda"] = lsoda = bench.against_lsoda(args.scene, progress=log)
    res["breakdown"] = bd = bench.breakdown(args.scene)
    lines = [
        f"scene {res['scene']}: {res['simulated_seconds']:.0f} s simulated (noise and the finite loop on)",
        f"  real-time factor: median {res['realtime_factor_median']:.0f}x "
        f"(range {res['realtime_factor_min']:.0f}-{res['realtime_factor_max']:.0f}x over 60 s chunks)",
        f"  Python memory held: {res['python_memory_first_chunk_bytes'] / 1e6:.2f} MB after the first chunk, "
        f"{res['python_memory_last_chunk_bytes'] / 1e6:.2f} MB after the last",
        f"  contact steps per sample: {res['steps_per_sample']:.2f}; compile {res['compile_seconds']:.1f} s; "
        f"stage travel {res['stage_travel_m'] * 1e3:.0f} mm"
        + (" (slid throughout)" if res["slid_throughout"] else " (NOT enough to slide throughout)"),
        (
            f"  {lsoda['seconds']:g} s of the whole instrument: {lsoda['instrument_s']:.3f} s "
            f"({lsoda['ns_per_tick']:.0f} ns per tick); scipy LSODA (rtol 1e-6, numpy rhs) on the bare "
            f"Eq. (26): {lsoda['lsoda_s']:.3f} s; the instrument is {lsoda['ratio']:.1f}x faster "
            f"({lsoda['ratio_range'][0]:.1f}-{lsoda['ratio_range'][1]:.1f}x turn by turn)"
            if lsoda
            else "  (no comparison with LSODA: it solves Eq. (26); this scene's contact is rate-and-state)"
        ),
        f"  where a tick's time goes ({bd['seconds']:g} s of sliding, tick by tick): the tick loop "
        f"{bd['tick_loop_ns_per_tick']:.0f} ns with the heads' noise, "
        f"{bd['tick_loop_quiet_ns_per_tick']:.0f} ns without; of that, the contact stepper "
        f"{bd['contact_ns_per_tick']:.0f} ns "
        f"and the loop, piezo, stage, heads, filters and ADC {bd['rest_of_loop_ns_per_tick']:.0f} ns; "
        f"the noise's draws alone take {bd['noise_alone_ns_per_tick']:.0f} ns, in the loop "
        f"{bd['noise_in_loop_ns_per_tick']:.0f} ns",
    ]
    for phase in ("stick", "slip"):
        ph = bd[phase]
        if ph is not None and ph["fraction"] > 0:
            lines.append(
                f"  {phase} ({'tip slower' if phase == 'stick' else 'tip faster'} than the drive, "
                f"{100 * ph['fraction']:.0f}% of the time): {ph['steps_per_sample']:.2f} contact steps "
                f"and {ph['rejected_per_sample']:.2f} rejected per sample"
            )
    emit(args, {**res, "environment": env}, "\n".join([describe(env), *lines]))
    return 0


def cmd_bench_interface(args) -> int:
    from .. import bench

    env = environment()

    seconds = positive("--seconds", args.seconds, "s")
    log = log_for(args)
    res = bench.interface(seconds, args.scene, progress=log)
    rt = res["round_trip_ms"]
    lines = [
        f"{res['seconds']:.0f} s of 10 kHz streaming at real time, scene {args.scene}",
        f"  command round trip while streaming: p50 {rt['p50']:.2f} ms, p99 {rt['p99']:.2f} ms "
        f"({rt['n']} pings)",
    ]
    for name, v in res["subscribers"].items():
        ok = "consistent" if v["consistent"] else "INCONSISTENT"
        lines.append(f"  {name:<13} received {v['received']:>6} blocks, gaps {v['gaps']:>6} ({ok})")
    lines.append(f"  server CPU: {100 * res['server_cpu_fraction']:.1f}% of one core")
    emit(args, {**res, "environment": env}, "\n".join([describe(env), *lines]))
    return 0


def cmd_bench(args) -> int:
    from .. import bench

    env = environment()

    log = log_for(args)
    result = bench.run(quick=args.quick, progress=log)
    if args.plot:
        bench.plot(result, args.plot)
    lines = [
        f"work-precision ({'quick' if args.quick else 'full'}); "
        f"compile time {result['compile_seconds']:.1f} s "
        "(excluded)",
        f"{'scene':<22} {'error':>6} {'lfa-sim (s)':>12} {'scipy (s)':>10} {'speed-up':>9} {'bound':>7}",
    ]
    for scene_name, per in result["per_scene"].items():
        for err, v in per.items():
            fmt = lambda x: "-" if x is None else f"{x:.4f}"  # noqa: E731
            times = lambda x: "-" if x is None else f"{x:.0f}x"  # noqa: E731
            lines.append(
                f"{scene_name:<22} {err:>6} {fmt(v['lfa_sim_s']):>12} {fmt(v['scipy_s']):>10} "
                f"{times(v['speedup']):>9} {times(v['bound']):>7}"
            )
    summary = lambda d: ", ".join(f"{k}: {'-' if v is None else f'{v:.0f}x'}" for k, v in d.items())  # noqa: E731
    floor = max(result["output_floor_s"].values())
    lines += [
        f"bound: scipy's time over {floor * 1e3:.2f} ms, the time to write the output alone",
        "lfa-sim's time over that floor, at 1e-3: "
        + ", ".join(
            f"{name} {per['1e-3']['over_floor']:.1f}x"
            for name, per in result["per_scene"].items()
            if per["1e-3"]["over_floor"] is not None
        ),
        "smallest speed-up over the scenes: " + summary(result["speedup_at_error"]),
        f"smallest where the bound leaves room for {result['target']:.0f}x: "
        + summary(result["speedup_at_error_where_reachable"]),
    ]
    if args.plot:
        lines.append(f"wrote {args.plot}")
    payload = {k: v for k, v in result.items() if args.json or k != "runs"}
    emit(args, {**payload, "environment": env}, "\n".join([describe(env), *lines]))
    return 0


def cmd_bench_abuse(args) -> int:
    from .. import bench

    env = environment()

    seconds = positive("--seconds", args.seconds, "s", high=600)
    from ..bench.abuse import ATTACKS
    from ..errors import ParameterError

    for name in args.attack or ():
        if name not in ATTACKS:
            raise ParameterError("--attack", name, "one of: " + ", ".join(ATTACKS))
    res = bench.abuse(seconds, progress=log_for(args), placement=args.placement, only=args.attack)
    cores = res["cores"]
    where = (
        f"the attackers on core(s) {cores['attackers']}, "
        f"the server and the bystander on {cores['server_and_bystander']}"
        if res["placement"] == "split" and cores["attackers"] != "any"
        else "every process on any core, the attackers at the lowest priority"
    )
    lines = [
        f"{res['attackers']} attackers, {res['seconds_per_attack']:g} s per attack; a bystander controller "
        "slides, pings every 10 ms and subscribes",
        f"placement {res['placement']}: {where}",
        f"{'attack':<22} {'sent':>9} {'alive':>5} {'RSS MB before/after':>20} {'p50 ms':>7} {'p99 ms':>7} "
        f"{'missed':>6}",
    ]
    for r in res["rows"]:
        fmt = lambda x: "-" if x is None else f"{x:.2f}"  # noqa: E731
        lines.append(
            f"{r['attack']:<22} {r['sent']:>9} {'yes' if r['server_alive'] else 'NO':>5} "
            f"{r['rss_before_MB']:>9.0f} / {r['rss_after_MB']:<8.0f} {fmt(r['bystander_p50_ms']):>7} "
            f"{fmt(r['bystander_p99_ms']):>7} {r['blocks_missed']:>6}"
        )
    fl = res["echo_floor"]
    lines.append(
        f"{'host alone (echo, spin)':<22} {'-':>9} {'-':>5} {'-':>20} "
        f"{fl['p50_ms']:>7.2f} {fl['p99_ms']:>7.2f} {'-':>6}"
    )
    lines.append(
        f"the bystander still sliding at the end: {'yes' if res['bystander_still_sliding'] else 'NO'}; "
        f"the last row is a trivial ZeroMQ echo (no lfa-sim) pinged every 10 ms while {res['attackers']} "
        "processes spin, placed as the attackers: the host's own floor"
    )
    emit(args, {**res, "environment": env}, "\n".join([describe(env), *lines]))
    return 0


def cmd_bench_secop(args) -> int:
    from .. import bench

    env = environment()
    seconds = positive("--seconds", args.seconds, "s")
    res = bench.secop_bench(seconds, rounds=int(args.rounds), progress=log_for(args))
    none, many = res["realtime_factor_none"], res["realtime_factor_clients"]
    lines = [
        f"SECoP updates to one activated client: {res['lines_per_s_realtime']:.0f} lines/s at real time, "
        f"{res['lines_per_s_max']:.0f} lines/s at --speed max",
        f"  the instrument at --speed max: {statistics.median(none):.0f}x real time with no SECoP client, "
        f"{statistics.median(many):.0f}x with {res['clients']} activated (median of {res['rounds']} rounds "
        f"in turn); ratio {res['ratio_median']:.3f} "
        f"({res['ratio_range'][0]:.3f}-{res['ratio_range'][1]:.3f})",
        f"  clients dropped: {res['clients_dropped']}",
    ]
    emit(args, {**res, "environment": env}, "\n".join([describe(env), *lines]))
    return 0


def cmd_bench_cold_start(args) -> int:
    from .. import bench
    from ..bench.coldstart import ENTRIES
    from ..errors import ParameterError

    env = environment()
    for name in args.entry or ():
        if name not in ENTRIES:
            raise ParameterError("--entry", name, "one of: " + ", ".join(ENTRIES))
    res = bench.cold_start(tuple(args.entry or ENTRIES), progress=log_for(args))
    lines = ["each entry as a fresh process, on an empty kernel cache (cold) and then on the one it filled:"]
    lines.append(f"  {'entry':<45} {'cold s':>7} {'warm s':>7}")
    for r in res["entries"].values():
        lines.append(f"  {r['what']:<45} {r['cold_s']:>7.1f} {r['warm_s']:>7.2f}")
    emit(args, {**res, "environment": env}, "\n".join([describe(env), *lines]))
    return 0


def cmd_bench_idle(args) -> int:
    from .. import bench

    env = environment()
    seconds = positive("--seconds", args.seconds, "s", high=600)
    res = bench.idle(seconds, progress=log_for(args))
    lines = [f"an idle server (fig6, nobody connected), {res['seconds']:g} s of wall time at each pace:"]
    for speed, v in res["paces"].items():
        lines.append(
            f"  --speed {speed:<8} CPU {100 * v['cpu_fraction_of_a_core']:.1f}% of a core, instrument time "
            f"{v['instrument_seconds_per_wall_second']:.2f} s per s"
        )
    emit(args, {**res, "environment": env}, "\n".join([describe(env), *lines]))
    return 0


def cmd_bench_sweep(args) -> int:
    from .. import bench

    env = environment()
    n = int(positive("--points", args.points, "", high=10_000, low=2))
    duration = positive("--duration", args.duration, "s", high=600, low=0.01)
    res = bench.sweep_bench(n, duration, progress=log_for(args))
    head = (
        f"{'workers':>8} {'points/s':>9} {'wall s':>8} {'compute/point s':>16} {'overhead/task s':>16} same"
    )
    lines = [f"a {n}-point sweep of fig6, {duration:g} s each, on a LocalCluster:", head]
    for w, r in res["workers"].items():
        lines.append(
            f"{w:>8} {r['points_per_s']:>9.2f} {r['wall_s']:>8.2f} {r['compute_per_point_s']:>16.4f} "
            f"{r['overhead_per_task_s']:>16.4f} {'yes' if r['same_numbers_as_1_worker'] else 'NO'}"
        )
    lines.append(f"scaling efficiency on 2 workers: {100 * res['scaling_efficiency']:.0f}%")
    emit(args, {**res, "environment": env}, "\n".join([describe(env), *lines]))
    return 0


def cmd_bench_velocity_step(args) -> int:
    from .. import bench

    env = environment()
    repeats = int(positive("--repeats", args.repeats, "", high=1000, low=1))
    res = bench.velocity_step_bench(repeats, progress=log_for(args))
    lines = [
        "rsfmodel's velocity steps (1 -> 10 um/s at 10 s, 40 s on a 100 Hz grid), the spring-slider "
        "without inertia;",
        "error: max |mu - mu_ref| against scipy Radau at rtol 1e-13; medians of "
        f"{res['repeats']} runs; rsfmodel is not in the registry: scipy on the same equations instead",
        f"  {'law':<6} {'error':>7} {'lfa-sim ms':>11} {'DOP853 ms':>10} {'LSODA ms':>9} "
        f"{'vs DOP853':>10} {'vs LSODA':>9}",
    ]
    for law, c in res["cases"].items():
        at, sp = c["seconds_at_error"], c["speedup"]
        for t in at["lfa-sim"]:

            def ms(x):
                return f"{x * 1e3:.2f}" if x else "-"

            def rx(x):
                return f"{x:.0f}x" if x else "-"

            lines.append(
                f"  {law:<6} {t:>7} {ms(at['lfa-sim'][t]):>11} {ms(at['DOP853'][t]):>10} "
                f"{ms(at['LSODA'][t]):>9} {rx(sp['DOP853'][t]):>10} {rx(sp['LSODA'][t]):>9}"
            )
    emit(args, {**res, "environment": env}, "\n".join([describe(env), *lines]))
    return 0


def register(sub) -> None:
    """The benchmarks' parsers."""
    bp = sub.add_parser(
        "bench", help="benchmarks", description="Benchmarks, measured side by side in one run."
    )
    bsub = bp.add_subparsers(dest="bench", metavar="BENCH", parser_class=Parser, required=True)
    wp = bsub.add_parser(
        "work-precision",
        help="time against error, lfa-sim tiers against scipy solve_ivp",
        description="Time against error on the paper's scenes: every lfa-sim tier against "
        "scipy's Radau, BDF and LSODA on Eq. (26) with a numpy right-hand side.",
    )
    wp.add_argument("--quick", action="store_true", help="short runs, fewer scenes (under a minute)")
    wp.add_argument("--plot", metavar="PNG", help="write the work-precision diagram")
    add_json(wp)
    wp.set_defaults(func=cmd_bench)
    rt = bsub.add_parser(
        "realtime",
        help="the instrument against the wall clock, and its memory over a long run",
        description="Run a scene (default fig6: noise and the finite-bandwidth loop on) for --duration "
        "simulated seconds on one core; print the median real-time factor over 60 s chunks and the "
        "memory held at the start and the end.",
    )
    rt.add_argument("--scene", default="fig6", help="scene name or TOML file (default fig6)")
    rt.add_argument("--duration", default="3600", metavar="S", help="simulated seconds (default 3600)")
    add_json(rt)
    rt.set_defaults(func=cmd_bench_realtime)
    bi = bsub.add_parser(
        "interface",
        help="the served instrument under load: round trips, subscribers' gaps, server CPU",
        description="Serve a scene at real time; three subscribers keep up and one is throttled; a client "
        "pings meanwhile. Prints the round-trip percentiles, every subscriber's gap count (checked "
        "against the blocks it received) and the server's CPU use.",
    )
    bi.add_argument("--scene", default="fig6", help="scene (default fig6)")
    bi.add_argument("--seconds", default="600", metavar="S", help="streaming time (default 600)")
    add_json(bi)
    bi.set_defaults(func=cmd_bench_interface)
    bs = bsub.add_parser(
        "sweep",
        help="a sweep's points per second on 1 and 2 local dask workers, and its scaling",
        description="Run the same sweep of fig6 (drive speed on a log grid) on a LocalCluster of 1 and 2 "
        "workers (each warmed first); print points per second, the scaling efficiency and the per-task "
        "overhead against a point's compute time. Needs the 'sweep' extra.",
    )
    bs.add_argument("--points", default="32", help="points in the sweep (default 32)")
    bs.add_argument("--duration", default="20", metavar="S", help="instrument time per point (default 20)")
    add_json(bs)
    bs.set_defaults(func=cmd_bench_sweep)
    sc = bsub.add_parser(
        "secop",
        help="the SECoP node: update lines per client, and the cost of activated clients at --speed max",
        description="Serve fig6 with --secop; count the update lines a second one activated client "
        "receives at real time and at --speed max (an lfa-zmq controller sliding), and measure the "
        "instrument's real-time factor at max with three activated clients against none, in turn.",
    )
    sc.add_argument("--seconds", default="6", metavar="S", help="wall time of each measurement (default 6)")
    sc.add_argument("--rounds", default="5", help="rounds of none/three clients, in turn (default 5)")
    add_json(sc)
    sc.set_defaults(func=cmd_bench_secop)
    bd = bsub.add_parser(
        "idle",
        help="what an idle served instrument costs: CPU and instrument time, at --speed max and realtime",
        description="Serve fig6 with nobody connected, at --speed max and at realtime, and measure the "
        "server's CPU use and how far instrument time runs over --seconds of wall time.",
    )
    bd.add_argument("--seconds", default="10", metavar="S", help="wall time per pace (default 10)")
    add_json(bd)
    bd.set_defaults(func=cmd_bench_idle)
    cs = bsub.add_parser(
        "cold-start",
        help="each entry point (serve, run, simulate) on an empty kernel cache, then warm",
        description="Run each entry point as a fresh process with an empty temporary kernel cache "
        "(NUMBA_CACHE_DIR), then again with the cache it filled; print the wall time of each: serve "
        "fig6 until it answers identify, run fig6 --duration 2, simulate (the default scene, 20 s).",
    )
    cs.add_argument(
        "--entry", action="append", metavar="NAME", help="serve, run or simulate (repeatable; default all)"
    )
    add_json(cs)
    cs.set_defaults(func=cmd_bench_cold_start)
    ab = bsub.add_parser(
        "abuse",
        help="the served instrument under attack: memory, a bystander's round trips and missed blocks",
        description="Serve fig6 at real time with a bystander controller sliding, pinging every 10 ms "
        "and subscribed; run each attack from eight attacker processes at full rate; print, per attack, "
        "whether the server lives, its memory before and after, the bystander's round-trip p50/p99 and "
        "missed blocks; last, the host's own floor (a trivial echo while eight processes spin).",
    )
    ab.add_argument("--seconds", default="10", metavar="S", help="each attack's duration (default 10)")
    ab.add_argument(
        "--placement",
        choices=("split", "shared"),
        default="split",
        help="split (default): the attackers on the last core, the server and the bystander on the others, "
        "as if the attackers were on other machines; shared: every process on any core, the attackers at "
        "the lowest priority (on a small host this measures its scheduler more than the server)",
    )
    ab.add_argument(
        "--attack",
        action="append",
        metavar="NAME",
        help="run only this attack (repeatable; the names are the table's first column, e.g. "
        "'fetch the ring'); default: all",
    )
    add_json(ab)
    ab.set_defaults(func=cmd_bench_abuse)
    vs = bsub.add_parser(
        "velocity-step",
        help="a rate-and-state velocity step: lfa-sim against scipy DOP853 and LSODA at equal error",
        description="rsfmodel's velocity-step examples (aging and slip laws) solved by lfa-sim's compiled "
        "Radau and by scipy's DOP853 and LSODA with a numpy right-hand side, each at a ladder of "
        "tolerances; prints the time each needs for an error of 1e-6, 1e-8 and 1e-10 in mu.",
    )
    vs.add_argument("--repeats", default="5", help="runs per point, the median taken (default 5)")
    add_json(vs)
    vs.set_defaults(func=cmd_bench_velocity_step)
