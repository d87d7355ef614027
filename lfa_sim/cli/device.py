"""The device commands: ``serve`` and ``keys``."""

from __future__ import annotations

from .common import add_json, emit, positive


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
    from ..server import ServeOptions, serve

    speed = _speed(args.speed)
    lease = positive("--lease-time", args.lease_time, "s", high=3600)
    serve(
        ServeOptions(
            scene=args.scene, bind=args.bind, data_bind=args.data_bind, speed=speed, lease_time=lease,
            server_key=args.server_key, client_keys=args.client_keys, record=args.record,
            overwrite=args.overwrite, scene_dirs=tuple(args.scenes or ()), verbose=args.verbose,
        )
    )  # fmt: skip
    return 0


def cmd_keys(args) -> int:
    from ..server import make_keys

    public, secret = make_keys(args.folder, args.name, force=args.force)
    emit(args, {"public": public, "secret": secret}, f"wrote {public} and {secret}")
    return 0


def register(sub) -> None:
    """The device commands' parsers."""
    sv = sub.add_parser(
        "serve",
        help="serve the instrument over ZeroMQ (lfa-zmq/1.0) as a device",
        description="Serve a scene as an LFA device: commands on a ROUTER socket (--bind), data blocks "
        "on a PUB socket (--data-bind, default the next port), paced to the wall clock unless --speed "
        "says otherwise. Loopback only, unless CurveZMQ keys are given.",
    )
    sv.add_argument("scene", nargs="?", default="table1", help="table1 (default), fig6, or a .toml file")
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
    sv.add_argument("-v", "--verbose", action="store_true", help="log requests and state changes on stderr")
    sv.add_argument("--server-key", default=None, help="the server's CurveZMQ NAME.key_secret file")
    sv.add_argument(
        "--client-keys", default=None, help="folder of the admitted clients' public NAME.key files"
    )
    sv.set_defaults(func=cmd_serve)
    ky = sub.add_parser("keys", help="make a CurveZMQ key pair for serve or for a client")
    ky.add_argument("folder", help="where to write NAME.key (public) and NAME.key_secret")
    ky.add_argument("--name", default="lfa", help="file name stem: letters, digits, _ or - (default lfa)")
    ky.add_argument("--force", action="store_true", help="replace an existing pair of that name")
    add_json(ky)
    ky.set_defaults(func=cmd_keys)
