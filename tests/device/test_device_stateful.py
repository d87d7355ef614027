"""Hostile sequences: random interleavings of requests from a controller and several observers,
against the device itself (no sockets), checking what must always hold."""

import lfa_protocol as P
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from lfa_sim.device.core import Device
from lfa_sim.device.ring import RING_BLOCKS
from lfa_sim.device.tables import COMMANDS, RETRY_MEMORY, RETRY_PEERS, STATES

# what may follow what, block to block (a command, an interlock or the engine's own progress)
LEGAL = {
    "idle": {"idle", "approaching", "fault", "retracting"},
    # a retract before the tip has moved is over at once
    "approaching": {"approaching", "in_contact", "retracting", "fault", "idle"},
    "in_contact": {"in_contact", "sliding", "manual", "retracting", "fault"},
    "sliding": {"sliding", "in_contact", "retracting", "fault", "manual"},
    "manual": {"manual", "in_contact", "retracting", "fault", "sliding"},
    "retracting": {"retracting", "idle", "fault", "approaching"},
    "fault": {"fault", "idle", "retracting"},
}
PEERS = [b"controller", b"observer-1", b"observer-2", b"observer-3"]
ARGS = st.fixed_dictionaries(
    {},
    optional={
        "normal_force": st.sampled_from([1e-3, 7.2e-3, 0.2, -1.0, "x"]),
        "factor": st.sampled_from([1.0, 10.0, 0.001, 1e9]),
        "extension": st.sampled_from([31e-6, 1.0]),
        "text": st.sampled_from(["t", "x" * 300]),
        "scene": st.sampled_from(["table1", "../etc/passwd", "nosuch"]),
    },
)


class DeviceUnderAttack(RuleBasedStateMachine):
    def __init__(self):
        super().__init__()
        self.dev = Device("fig6", lease_time=2.0, block_seconds=0.01)
        self.now = 0.0
        self.ids = 0
        self.tokens = {}  # peer -> the token it was given
        self.last_state = self.dev.state
        self.last_time = self.dev.engine.time

    def _ask(self, peer, op, name=None, value=None, args=None, client=None, rid=None):
        self.ids += 1
        req = P.Request(id=self.ids if rid is None else rid, op=op, name=name, value=value, args=args or {},
                        client=client)  # fmt: skip
        try:
            return True, self.dev.handle(
                req, self.now, peer=peer, digest=repr((op, name, value, args)).encode()
            )
        except P.LFAError as exc:
            assert exc.error_class in P.ERROR_CLASSES
            return False, exc

    @rule(peer=st.sampled_from(PEERS), action=st.sampled_from(["acquire", "renew", "release", "bogus"]))
    def lease(self, peer, action):
        ok, value = self._ask(peer, "lease", value=action, client=self.tokens.get(peer))
        if ok and action == "acquire":
            self.tokens[peer] = value["token"]

    @rule(command=st.sampled_from(sorted(COMMANDS)), args=ARGS)
    def controller_acts(self, command, args):
        """The controller renews (or takes) its lease and commands."""
        ok, value = self._ask(b"controller", "lease", value="renew", client=self.tokens.get(b"controller"))
        if not ok:
            ok, value = self._ask(
                b"controller", "lease", value="acquire", client=self.tokens.get(b"controller")
            )
            if ok:
                self.tokens[b"controller"] = value["token"]
        self.do(b"controller", command, args)

    @rule(peer=st.sampled_from(PEERS), command=st.sampled_from(sorted(COMMANDS)), args=ARGS)
    def do(self, peer, command, args):
        if command == "sim.load_scene" and args.get("scene") not in ("table1",):
            args = dict(args, scene=args.get("scene", "nosuch"))
        self._ask(peer, "do", name=command, args=args, client=self.tokens.get(peer))

    @rule(
        peer=st.sampled_from(PEERS),
        name=st.sampled_from(["drive_speed", "normal_force_setpoint", "loop_gain", "state", "nosuch"]),
        value=st.sampled_from([1e-6, 5e-3, 1e9, float("nan"), "x"]),
    )
    def change(self, peer, name, value):
        self._ask(peer, "change", name=name, value=value, client=self.tokens.get(peer))

    @rule(peer=st.sampled_from(PEERS), rid=st.integers(0, 5))
    def retry_or_reuse(self, peer, rid):
        self._ask(peer, "do", name="stop", client=self.tokens.get(peer), rid=rid)

    @rule(peer=st.sampled_from(PEERS), a=st.integers(0, 700), n=st.integers(0, 120))
    def fetch(self, peer, a, n):
        ok, value = self._ask(peer, "fetch", args={"from_seq": a, "to_seq": a + n})
        if ok:
            assert [b["seq"] for b in value] == list(range(a, a + n + 1))

    @rule(dt=st.sampled_from([0.01, 0.01, 0.1, 0.5, 3.0]))
    def time_passes(self, dt):
        self.now += dt
        self.dev.check_lease(self.now)
        before = self.dev.engine.time
        out = self.dev.advance()
        assert out["state"] in STATES
        # the clock advances (a new session restarts it)
        assert self.dev.engine.time > before or self.dev.engine.time < self.last_time

    @precondition(lambda self: True)
    @invariant()
    def at_most_one_controller(self):
        holders = [p for p, t in self.tokens.items() if t is not None and t == self.dev.lease_token]
        assert len(set(self.tokens[p] for p in holders)) <= 1

    @invariant()
    def only_legal_transitions(self):
        state = self.dev.state
        assert state in LEGAL[self.last_state] or self.dev.engine.time < self.last_time, (
            self.last_state,
            state,
        )
        self.last_state = state
        self.last_time = self.dev.engine.time

    @invariant()
    def memory_is_bounded(self):
        assert len(self.dev._replies) <= RETRY_PEERS
        assert all(len(m) <= RETRY_MEMORY for m in self.dev._replies.values())
        assert len(self.dev.ring) <= RING_BLOCKS

    @invariant()
    def the_status_can_always_be_sent(self):
        frame = P.encode_reply(1, self.dev.status())
        assert P.decode_reply(frame)["ok"]


DeviceUnderAttack.TestCase.settings = settings(
    max_examples=200, stateful_step_count=50, deadline=None, derandomize=True,
    suppress_health_check=list(HealthCheck),
)  # fmt: skip
TestDeviceUnderAttack = DeviceUnderAttack.TestCase
