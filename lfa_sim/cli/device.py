"""The device commands: ``serve``, ``ctl`` and ``keys``."""

from __future__ import annotations

import sys
import time

from .common import add_json, emit, positive, scene_help

#: what ``ctl watch`` shows, with the unit and the scale it is printed in
WATCHED = (
    ("normal_force", "mN", 1e3),
    ("lateral_force", "mN", 1e3),
    ("depth", "um", 1e6),
    ("piezo_extension", "um", 1e6),
    ("stage_position", "mm", 1e3),
)


def _speed(text: str) -> float:
    if text == "realtime":
        return 1.0
    if text == "max":
        return float("inf")
    try:
        x = float(text)
    except ValueError:
        x = float("nan")
    if not 0.01 <= x <= 1e4:
        from ..errors import ParameterError

        raise ParameterError("--speed", text, "realtime, a factor on real time from 0.01 to 10000, or max")
    return x


def cmd_serve(args) -> int:
    from ..device.zmq.serving import ServeOptions, serve

    speed = _speed(args.speed)
    lease = positive("--lease-time", args.lease_time, "s", high=3600)
    idle = positive("--secop-idle", args.secop_idle, "s", low=1.0, high=86400.0)
    serve(
        ServeOptions(
            scene=args.scene, bind=args.bind, data_bind=args.data_bind, speed=speed, lease_time=lease,
            server_key=args.server_key, client_keys=args.client_keys, record=args.record,
            overwrite=args.overwrite, scene_dirs=tuple(args.scenes or ()), verbose=args.verbose,
            secop=args.secop, secop_idle=idle, data_dir=args.data_dir,
        )
    )  # fmt: skip
    return 0


def _ctl_inject(lfa, args) -> tuple:
    """``inject KIND`` or ``clear-injected``: no lease needed (a fault comes from the world)."""
    from ..errors import ParameterError

    if args.action == "clear-injected":
        n = lfa.clear_injected()
        return {"action": args.action, "cleared": n}, f"clear-injected: {n} fault(s) ended"
    if not args.kind:
        raise ParameterError("KIND", None, "the fault's kind after inject (describe lists them: ctl kinds)")
    params = {}
    for text in args.param:
        name, sep, raw = text.partition("=")
        if not sep:
            raise ParameterError("--param", text, "NAME=VALUE, e.g. --param frequency=60")
        try:
            params[name.strip()] = float(raw)
        except ValueError:
            params[name.strip()] = raw.strip()
    if args.head:
        params["head"] = args.head
    size = None if args.size is None else positive_or_any("--size", args.size)
    duration = None if args.duration is None else positive("--for", args.duration, "s", high=1e6)
    f = lfa.inject(args.kind, size=size, duration=duration, **params)
    kinds = lfa.describe().get("faults", {})
    unit = kinds.get(f["kind"], {}).get("size", {}).get("units", "")
    lasting = (
        "until clear-injected" if f.get("duration") in (None, float("inf")) else f"for {f['duration']:g} s"
    )
    return {
        "action": args.action,
        "injected": f,
    }, f"injected {f['kind']}, size {f['size']:g} {unit}, {lasting}"


def positive_or_any(name: str, text: str) -> float:
    from ..errors import ParameterError

    try:
        return float(text)
    except ValueError:
        raise ParameterError(name, text, "a number in the kind's unit") from None


def _ctl_do(lfa, action: str) -> str:
    """One action that needs the lease, taken for it and given back."""
    from lfa_driver import LFAError

    with lfa.control():
        if action == "stop":
            if lfa.read("state") != "sliding":
                return f"not sliding (state {lfa.read('state')}): nothing to stop"
            lfa.stop()
        elif action == "retract":
            lfa.retract()
        elif action == "clear-fault":
            if lfa.read("state") != "fault":
                return f"no fault latched (state {lfa.read('state')})"
            deadline = time.monotonic() + 120.0  # the tip may still be retracting
            while True:
                try:
                    lfa.do("clear_fault")
                    break
                except LFAError as exc:
                    if "retracting" not in exc.text or time.monotonic() > deadline:
                        raise
                    time.sleep(0.1)
        elif action == "tare":
            lfa.tare()
    return f"{action}: done; state {lfa.read('state')}"


def _watch(lfa, args, out) -> None:
    """Live values, one line each ``--interval`` s, ``--count`` times (0: until Ctrl-C)."""
    names = "".join(f" {n.split('_')[0] + ' ' + u:>13}" for n, u, _ in WATCHED)
    head = f"{'time s':>10} {'state':<12}" + names
    print(head, file=out, flush=True)
    n = 0
    while args.count == 0 or n < args.count:
        st = lfa.status()
        vals = "".join(f" {lfa.read(name) * scale:>13.5g}" for name, _, scale in WATCHED)
        fault = f"  fault: {st['fault']}" if st.get("fault") else ""
        print(f"{st['time']:>10.2f} {st['state']:<12}{vals}{fault}", file=out, flush=True)
        n += 1
        if args.count == 0 or n < args.count:
            time.sleep(args.interval)


def cmd_ctl(args) -> int:
    from lfa_driver import LFA, LFAError

    from ..errors import ParameterError

    interval = positive("--interval", args.interval, "s", high=60.0, low=0.05)
    args.interval = interval
    if args.count < 0:
        raise ParameterError("--count", args.count, "a whole number >= 0 (0: until Ctrl-C)")
    timeout = positive("--timeout", args.timeout, "s", high=600.0)
    try:
        with LFA(args.endpoint, timeout=timeout) as lfa:
            if args.action == "status":
                st = lfa.status()
                info = lfa.identify()
                values = {name: lfa.read(name) for name, _, _ in WATCHED}
                payload = {**st, "scene": info["scene"], "session": info["session"], **values}
                lines = [
                    f"{info['instrument']} at {args.endpoint}: scene {info['scene']}, state {st['state']}"
                    + (f", fault: {st['fault']}" if st["fault"] else "")
                    + (", controlled by a client" if st["controlled"] else ", nobody in control"),
                    f"  instrument time {st['time']:.3f} s, block {st['seq']}",
                ]
                lines += [f"  {name:<16} {values[name] * sc:.6g} {u}" for name, u, sc in WATCHED]
                for f in st.get("injected", []):
                    lines.append(
                        f"  injected: {f['kind']} (size {f['size']:g}){'' if f.get('on') else ', due'}"
                    )
                if st.get("recording"):
                    r = st["recording"]
                    err = f": {r['error']}" if r["error"] else ""
                    lines.append(f"  recording to {r['file']} ({r['entry']}){err}")
                emit(args, payload, "\n".join(lines))
            elif args.action == "watch":
                _watch(lfa, args, sys.stdout)
            elif args.action in ("inject", "clear-injected"):
                emit(args, *_ctl_inject(lfa, args))
            else:
                text = _ctl_do(lfa, args.action)
                emit(args, {"action": args.action, "state": lfa.read("state")}, text)
    except LFAError as exc:
        print(f"lfa-sim ctl {args.action}: {exc}", file=sys.stderr)
        return 1
    return 0


def cmd_keys(args) -> int:
    from ..device.zmq.admission import make_keys

    public, secret = make_keys(args.folder, args.name, force=args.force)
    emit(args, {"public": public, "secret": secret}, f"wrote {public} and {secret}")
    return 0


def register(sub) -> None:
    """The device commands' parsers."""
    sv = sub.add_parser(
        "serve",
        help="serve the instrument as a device: lfa-zmq/1.2 (1.1, 1.0) over ZeroMQ, SECoP with --secop",
        description="Serve a scene as an LFA device: commands on a ROUTER socket (--bind), data blocks "
        "on a PUB socket (--data-bind, default the next port), paced to the wall clock unless --speed "
        "says otherwise. Loopback only, unless CurveZMQ keys are given.",
    )
    sv.add_argument("scene", nargs="?", default="table1", help=scene_help())
    sv.add_argument("--bind", default="tcp://127.0.0.1:5555", help="command endpoint")
    sv.add_argument("--data-bind", default=None, help="data endpoint (default: the command port + 1)")
    sv.add_argument("--speed", default="realtime", help="realtime (default), a factor such as 10, or max")
    sv.add_argument("--lease-time", default="2", metavar="S", help="control lease in s (default 2)")
    sv.add_argument("--record", default=None, metavar="FILE.h5", help="record every block (NeXus HDF5, SWMR)")
    sv.add_argument("--overwrite", action="store_true", help="let --record replace an existing file")
    sv.add_argument(
        "--scenes",
        action="append",
        metavar="DIR",
        help="a folder of NAME.toml scenes that clients may load by name (repeatable)",
    )
    sv.add_argument(
        "--data-dir", default=".", metavar="DIR",
        help="the folder `do record NAME` writes NAME.h5 into (default: the current folder)",
    )  # fmt: skip
    sv.add_argument(
        "--secop", default=None, metavar="HOST:PORT",
        help="serve a SECoP node too (line-based JSON over TCP, e.g. 127.0.0.1:10767; loopback only)",
    )  # fmt: skip
    sv.add_argument(
        "--secop-idle", default="60", metavar="S",
        help="close a SECoP connection that has sent nothing and read no updates for S s (default 60)",
    )  # fmt: skip
    sv.add_argument("-v", "--verbose", action="store_true", help="log requests and state changes on stderr")
    sv.add_argument("--server-key", default=None, help="the server's CurveZMQ NAME.key_secret file")
    sv.add_argument(
        "--client-keys", default=None, help="folder of the admitted clients' public NAME.key files"
    )
    sv.set_defaults(func=cmd_serve)
    ct = sub.add_parser(
        "ctl",
        help="the instrument from the shell: status, stop, retract, clear-fault, tare, watch, inject",
        description="Look at a served instrument, or act on it: status (state, fault, the last measured "
        "values), stop (the stage), retract (the tip), clear-fault (once retracted), tare (zero the "
        "forces, the tip out of contact), watch (live values until Ctrl-C), inject KIND (a fault on "
        "demand: --size, --for S, --head, --param) and clear-injected. The actions take the control "
        "lease for their time, and fail with a message if another client holds it; inject and "
        "clear-injected need no lease (a fault comes from the world, while a script keeps control).",
    )
    ct.add_argument(
        "action",
        choices=("status", "stop", "retract", "clear-fault", "tare", "watch", "inject", "clear-injected"),
    )
    ct.add_argument("kind", nargs="?", default=None, metavar="KIND",
                    help="inject: the fault's kind (describe lists them, with units)")  # fmt: skip
    ct.add_argument(
        "--size", default=None, help="inject: the fault's size in its kind's unit (default the kind's)"
    )
    ct.add_argument("--for", dest="duration", default=None, metavar="S",
                    help="inject: how long it lasts, s (default: until clear-injected)")  # fmt: skip
    ct.add_argument(
        "--head", choices=("lateral", "normal"), default=None, help="inject: the head a head fault strikes"
    )
    ct.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="inject: another parameter of the kind (repeatable), e.g. frequency=60")  # fmt: skip
    ct.add_argument("--endpoint", default="tcp://127.0.0.1:5555", help="the instrument's command socket")
    ct.add_argument("--timeout", default="5", metavar="S", help="seconds to wait for each reply (default 5)")
    ct.add_argument("--interval", default="0.5", metavar="S", help="watch: s between lines (default 0.5)")
    ct.add_argument(
        "--count", type=int, default=0, metavar="N", help="watch: lines (default 0: until Ctrl-C)"
    )
    add_json(ct)
    ct.set_defaults(func=cmd_ctl)
    ky = sub.add_parser("keys", help="make a CurveZMQ key pair for serve or for a client")
    ky.add_argument("folder", help="where to write NAME.key (public) and NAME.key_secret")
    ky.add_argument("--name", default="lfa", help="file name stem: letters, digits, _ or - (default lfa)")
    ky.add_argument("--force", action="store_true", help="replace an existing pair of that name")
    add_json(ky)
    ky.set_defaults(func=cmd_keys)
