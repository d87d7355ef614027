"""How ``lfa-sim serve`` serves: its options, one frozen dataclass (the command line's flags)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class ServeOptions:
    """How ``lfa-sim serve`` serves: endpoints, pacing, the lease, keys, recording."""

    scene: str = "table1"
    bind: str = "tcp://127.0.0.1:5555"
    data_bind: str | None = None  # default: the command port + 1
    speed: float = 1.0  # instrument seconds per wall second; inf: as fast as it runs
    lease_time: float = 2.0  # s
    block_seconds: float = 0.1  # s of instrument time per published block
    server_key: str | None = None  # CurveZMQ: the server's NAME.key_secret
    client_keys: str | None = None  # CurveZMQ: the folder of admitted public keys
    record: str | None = None  # an HDF5 file to record every block into
    overwrite: bool = False  # replace an existing recording file
    secop: str | None = None  # HOST:PORT of a SECoP node beside lfa-zmq (loopback only)
    secop_idle: float = 60.0  # s: a SECoP connection that sends nothing and reads no updates is closed
    data_dir: str = "."  # where do record writes NAME.h5
    scene_dirs: tuple = ()  # folders of scenes sim.load_scene may name
    verbose: bool = False  # log requests and state changes on stderr
    log: object = field(default=None, compare=False)  # where lines go (default: stderr)
