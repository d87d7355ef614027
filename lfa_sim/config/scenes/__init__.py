"""Scenes: a contact, an operating point and an instrument, as TOML files.

A scene file has one table per section of the schema (:mod:`lfa_sim.config.schema`):
``[contact]`` (Table I; ``k_l`` belongs to ``[springs]``), ``[operating]``,
``[springs]``, ``[heads.lateral]``, ``[heads.normal]``, ``[daq]``,
``[piezo]``, ``[loop]``, ``[stage]``, ``[approach]``, ``[calibration]``
(``seed`` and the tolerances of the true constants) and ``[integration]``.
Every value is in SI units; everything left out takes its default (``lfa-sim
scene`` lists them all with their units).  Unknown sections or keys, and values out
of range, are errors that name the key, the value and what was expected.

Built-in scenes: ``table1`` (the default), ``fig6`` (7.2 mN, 28 um/s,
k_l = 137 N/m, R = 4 um: the stick-slip of Fig. 6), ``rate_state`` (a classical
rate-and-state contact, the aging law, under the same instrument, calibrated exactly) and
``faults`` (fig6 with a schedule of faults, ``[[faults]]``: see :mod:`lfa_sim.engine.faults`).
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field, fields, replace

from ...engine import Engine
from ...engine import faults as _faults
from ...errors import ParameterError
from ...instrument import FeedbackLoop, Instrument, Tolerances, draw_true
from ...physics.parameters import Parameters
from .. import schema

HERE = os.path.dirname(os.path.abspath(__file__))
BUILTIN = ("table1", "fig6", "rate_state", "faults")


@dataclass(frozen=True)
class Scene:
    """A validated scene: what the engine needs, in SI units."""

    name: str
    contact: Parameters
    normal_force: float  # N, the loop's setpoint
    drive_speed: float  # m/s
    nominal: Instrument
    tolerances: Tolerances = field(default_factory=Tolerances)
    seed: int = 0
    rtol: float = 1e-5
    #: the ``[[faults]]`` schedule (lfa_sim.engine.faults), each as a plain table
    faults: tuple = ()

    @property
    def true(self) -> Instrument:
        """The instrument as it really is (drawn from the seed within the tolerances)."""
        return draw_true(self.nominal, self.seed, self.tolerances)

    def engine(self, **changes) -> Engine:
        sc = replace(self, **changes) if changes else self
        eng = Engine(
            sc.contact, sc.normal_force, sc.drive_speed, nominal=sc.nominal, true=sc.true, seed=sc.seed,
            rtol=sc.rtol,
        )  # fmt: skip
        for fault in _faults.schedule([dict(f) for f in sc.faults]):
            eng.faults.add(fault)
        return eng

    def as_dict(self) -> dict:
        """The scene as nested plain data, in the sections of a scene file (recordings, ``--json``)."""

        def dc(obj):
            return {f.name: getattr(obj, f.name) for f in fields(obj)}

        contact = self.contact.as_dict()
        contact.pop("k_l")  # the springs' value
        out = {
            "name": self.name,
            "contact": contact,
            "operating": {"normal_force": self.normal_force, "drive_speed": self.drive_speed},
        }
        for f in fields(Instrument):
            node = out
            *parents, leaf = schema.INSTRUMENT_SECTIONS.get(f.name, f.name).split(".")
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = dc(getattr(self.nominal, f.name))
        out["calibration"] = {"seed": self.seed, **dc(self.tolerances)}
        out["integration"] = {"rtol": self.rtol}
        if self.faults:
            out["faults"] = [dict(f) for f in self.faults]
        return out


def _tables(data: dict) -> dict:
    """``{section name: table}`` from parsed TOML, the ``[heads.*]`` tables flattened."""
    if not isinstance(data, dict):
        raise ParameterError("scene", data, "a table of sections")
    top = {name.split(".")[0] for name in schema.SECTION}
    out = {}
    for key, table in data.items():
        if key == "faults":  # the schedule: an array of tables (from_dict)
            continue
        if key not in top:
            raise ParameterError(f"[{key}]", table, "a section among " + ", ".join(sorted(top)))
        if key == "heads":
            if not isinstance(table, dict):
                raise ParameterError("heads", table, "the tables heads.lateral and heads.normal")
            for sub, t in table.items():
                if f"heads.{sub}" not in schema.SECTION:
                    raise ParameterError(f"heads.{sub}", t, "heads.lateral or heads.normal")
                out[f"heads.{sub}"] = t
        else:
            out[key] = table
    return out


def from_dict(data: dict, name: str = "scene") -> Scene:
    """Validate nested scene data (as parsed from TOML); every value checked by the schema."""
    tables = _tables(data)
    contact_table = tables.get("contact", {})
    if isinstance(contact_table, dict) and "k_l" in contact_table:
        raise ParameterError(
            "contact.k_l", contact_table["k_l"], "k_l in [springs] (the unit's lateral spring)"
        )
    v = {s: schema.validate_section(s, tables.get(s, {})) for s in schema.SECTION}
    parts = {}
    for f in fields(Instrument):  # every component from its own table
        parts[f.name] = replace(f.default_factory(), **v[schema.INSTRUMENT_SECTIONS.get(f.name, f.name)])
    pz = parts["piezo"]
    # the loop's output limit follows the piezo's range unless the scene sets it
    loop = parts["loop"] = replace(FeedbackLoop(output_high=pz.range), **v["loop"])
    if loop.output_high > pz.range or loop.output_low >= loop.output_high:
        raise ParameterError(
            "loop.output_high",
            loop.output_high,
            f"above output_low and at most the piezo range {pz.range:g} m",
        )
    approach = parts["approach"]
    if not (approach.approach_start < approach.surface_at < pz.range):
        raise ParameterError(
            "approach.surface_at",
            approach.surface_at,
            f"within the piezo range (0, {pz.range:g}) m, above approach_start",
        )
    inst = Instrument(**parts)
    springs = inst.springs
    cal = dict(v["calibration"])
    seed = cal.pop("seed", schema.VALUES["calibration.seed"].default)
    operating = replace(schema.OperatingPoint(), **v["operating"])
    integration = replace(schema.Integration(), **v["integration"])
    schedule = _faults.schedule(data["faults"]) if "faults" in data else []
    return Scene(
        name=name,
        contact=Parameters(**v["contact"]).with_(k_l=springs.k_l),
        normal_force=operating.normal_force,
        drive_speed=operating.drive_speed,
        nominal=inst,
        tolerances=replace(Tolerances(), **cal),
        seed=seed,
        rtol=integration.rtol,
        faults=tuple(f.as_dict() for f in schedule),
    )


def load(spec: str = "table1") -> Scene:
    """A built-in scene by name, or a TOML file by path."""
    if spec in BUILTIN:
        path = os.path.join(HERE, f"{spec}.toml")
        name = spec
    else:
        path = spec
        name = os.path.splitext(os.path.basename(spec))[0]
        if not os.path.isfile(path):
            raise ParameterError(
                "scene", spec, "a built-in scene (" + ", ".join(BUILTIN) + ") or a TOML file"
            )
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("scene", spec, f"valid TOML ({exc})") from None
    return from_dict(data, name)


def from_text(text: str, name: str = "scene") -> Scene:
    """A scene from TOML text (a request's ``args.toml``); a parse error says where, not what."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("scene", f"({len(text)} characters of TOML)", f"valid TOML ({exc})") from None
    return from_dict(data, name)


def with_overrides(sc: Scene, assignments) -> Scene:
    """The scene with ``section.key=value`` assignments (``--set``), each checked by the schema."""
    data = sc.as_dict()
    name = data.pop("name")
    for text in assignments:
        path, sep, raw = text.partition("=")
        path = path.strip()
        if not sep or path not in schema.VALUES:
            if path.startswith("contact.k_l"):
                raise ParameterError(path, raw, "springs.k_l (the unit's lateral spring)")
            raise ParameterError(
                path or text, raw, "SECTION.KEY=VALUE with SECTION.KEY one of " + ", ".join(schema.VALUES)
            )
        val = schema.VALUES[path].check(raw, text=True)
        section, key = schema.VALUES[path].section, schema.VALUES[path].key
        node = data
        for part in section.split("."):
            node = node[part]
        node[key] = val
    return from_dict(data, name)


__all__ = ["Scene", "load", "from_dict", "from_text", "with_overrides", "BUILTIN"]
