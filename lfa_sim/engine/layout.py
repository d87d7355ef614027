"""The engine's packed arrays: named slots for its state, its modes and its settings,
the columns of a block (the channels) and the bits of its flag word.

The compiled tick loop reads and writes only through these names; only the
facade (:class:`lfa_sim.engine.Engine`) builds and touches the arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

# -- float state ``es`` -------------------------------------------------------------------
E_T = 0  # instrument time of the last sample (s)
E_H = 1  # the contact stepper's next step size (s)
E_TPHASE = 2  # when the present phase began (s)
E_FNMEAS = 3  # the last measured normal force (N)
E_CMD = 4  # the piezo command (m)
E_EXT = 5  # the piezo extension at the end of the last sample (m)
E_EREF = 6  # the depth channel's zero: piezo monitor less normal deflection at the contact point (m),
# found at each approach by the facade's ContactFinder from the measured signals
E_DL = 7  # last measured deflections (m): the next inversion of the S-curves starts there
E_DN = 8
# the last inversions' voltages (V) and the reciprocal slopes of the nominal S-curves there
# (m/V; 0: none yet): the next inversion starts a Newton step ahead of the last deflection
E_VL = 9
E_RSL = 10
E_VN = 11
E_RSN = 12
N_ENGINE = 13

# -- integer modes ``md`` -----------------------------------------------------------------
MD_PHASE = 0  # one of the phases below
MD_CONTACT = 1  # 1 while the tip is in contact
MD_STATUS = 2  # the contact stepper's last failure (numerics status; INCOMPLETE: short output)
MD_IDEAL = 3  # 1: an ideal loop (F_n held exactly, the reduced tier)
MD_RIGID = 4  # 1: a rigid reference sample with a lateral stop (calibration)
MD_AUTOSTART = 5  # 1: the stage starts by itself after landing and t0 (0: it waits for start())
MD_SAMPLES = 6  # samples advanced since the engine was made
MD_RATE_STATE = 7  # 1: a classical rate-and-state contact (no indentation; state variables in y)
MD_DISTURBED = 8  # 1: the heads' disturbance rows (Work.dist, V at each ADC input) are added
N_MODES = 9

#: status of a step whose dense output did not reach the period's end
INCOMPLETE = 99

# -- float settings ``st`` ----------------------------------------------------------------
ST_SURFACE = 0  # true piezo extension where the unloaded tip touches the sample (m)
ST_APPROACH_SPEED = 1  # piezo speed while approaching and retracting (m/s)
ST_RTOL = 2  # relative tolerance of the contact integration (1)
ST_MONITOR = 3  # piezo monitor: volts per metre of extension (V/m)
ST_C_NN = 4  # compliance of the true unit (m/N), Eq. (18): dz = c_nn F_n + c_nl F_l
ST_C_NL = 5
ST_C_LL = 6  # dx = c_ll F_l at F_n = 0
ST_RETRACTED = 7  # the piezo extension of the retracted tip (m)
ST_THETA1 = 8  # rate-and-state: the state variables a fresh contact starts with (s)
ST_THETA2 = 9
N_SETTINGS = 10

# -- phases -------------------------------------------------------------------------------
APPROACH, LOADED, SLIDING, MANUAL, RETRACT = 0, 1, 2, 3, 4
PHASE_NAMES = {
    APPROACH: "approaching",
    LOADED: "in contact",
    SLIDING: "sliding",
    MANUAL: "manual piezo",
    RETRACT: "retracting",
}


# -- channels: the columns of a block -----------------------------------------------------
@dataclass(frozen=True)
class Channel:
    """One column of a data block: what it is, its unit, its type on the wire."""

    name: str
    units: str
    help: str
    dtype: str = "<f8"
    simulated: bool = False  # the simulator's truth, which a real instrument cannot measure


CHANNEL_SPECS = (
    Channel("lateral_head", "V", "lateral focus-error head, after the anti-alias filter and the ADC"),
    Channel("normal_head", "V", "normal focus-error head, after the anti-alias filter and the ADC"),
    Channel("piezo_monitor", "V", "the piezo amplifier's monitor output"),
    Channel("lateral_force", "N", "lateral force F_l from the heads through the nominal calibration"),
    Channel("normal_force", "N", "normal force F_n from the heads through the nominal calibration"),
    Channel("depth", "m", "tip depth: piezo extension less normal deflection, zero at the contact point"),
    Channel("piezo_extension", "m", "piezo extension"),
    Channel("stage_position", "m", "position of the sample stage"),
    Channel("true_lateral_force", "N", "the lateral force the unit really applies", simulated=True),
    Channel("true_normal_force", "N", "the normal force the unit really applies", simulated=True),
    Channel("true_depth", "m", "the tip's real penetration depth", simulated=True),
    Channel("flags", "1", "bit field, see FLAGS", dtype="<u2"),
)
CHANNELS = tuple(c.name for c in CHANNEL_SPECS)
CHANNEL_UNITS = {c.name: c.units for c in CHANNEL_SPECS}
N_CH = len(CHANNELS)
(
    CH_LATERAL_HEAD,
    CH_NORMAL_HEAD,
    CH_PIEZO_MONITOR,
    CH_LATERAL_FORCE,
    CH_NORMAL_FORCE,
    CH_DEPTH,
    CH_PIEZO_EXTENSION,
    CH_STAGE_POSITION,
    CH_TRUE_LATERAL_FORCE,
    CH_TRUE_NORMAL_FORCE,
    CH_TRUE_DEPTH,
    CH_FLAGS,
) = range(N_CH)

# -- flag bits ----------------------------------------------------------------------------
FLAG_ADC_LATERAL = 1
FLAG_ADC_NORMAL = 2
FLAG_PEAK_LATERAL = 4
FLAG_PEAK_NORMAL = 8
FLAG_PIEZO_STOP = 16
FLAG_STAGE_LIMIT = 32
FLAG_LOOP_SATURATED = 64
FLAG_NO_CONTACT = 128
FLAG_LOW_LIGHT_LATERAL = 256  # the head's sum signal: its light below 90% of its power
FLAG_LOW_LIGHT_NORMAL = 512
FLAG_NAMES = {
    FLAG_ADC_LATERAL: "lateral ADC over range",
    FLAG_ADC_NORMAL: "normal ADC over range",
    FLAG_PEAK_LATERAL: "lateral head at or past its peak",
    FLAG_PEAK_NORMAL: "normal head at or past its peak",
    FLAG_PIEZO_STOP: "piezo at an end stop",
    FLAG_STAGE_LIMIT: "stage at its travel limit",
    FLAG_LOOP_SATURATED: "feedback output limited",
    FLAG_NO_CONTACT: "tip out of contact",
    FLAG_LOW_LIGHT_LATERAL: "lateral head light low (sum signal)",
    FLAG_LOW_LIGHT_NORMAL: "normal head light low (sum signal)",
}

#: below this depth (m) a contact whose step size collapses is taken as pulled off
PULL_OFF_DEPTH = 1e-9
#: depth (m) from which a tip that reaches the surface starts indenting
LANDING_SEED = 1e-12
