"""Pictures: stability maps (Fig. 8) and steady friction curves (Fig. 7).

matplotlib is an optional extra (``pip install 'lfa-sim[plot]'``).
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import LfaSimError
from ..physics.parameters import Parameters

UM_S = 1e6  # m/s -> um/s for axis labels
MN = 1e3  # N -> mN


def pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - depends on the installation
        raise LfaSimError("pictures need matplotlib: pip install 'lfa-sim[plot]'") from None
    return plt


def _draw_map(ax, base: Parameters, maps, fam_name):
    """Shade the base map, draw the stability boundary of each family member."""
    from matplotlib.colors import ListedColormap

    val0, m0 = maps[0]
    V = m0.drive_speed * UM_S
    F = m0.normal_force * MN
    ax.pcolormesh(
        V,
        F,
        (~m0.stable).astype(float),
        cmap=ListedColormap(["white", "#f6c9b5"]),
        shading="nearest",
        vmin=0,
        vmax=1,
        rasterized=True,
    )
    if np.any(m0.dF_dv > 0):
        ax.contourf(V, F, m0.dF_dv, levels=[0.0, np.inf], colors=["#d9d9d9"], alpha=0.6)
    ax.contour(V, F, m0.in_domain.astype(float), levels=[0.5], colors="k", linestyles=":", linewidths=0.8)
    colors = ["#1b4f9c", "#c0392b", "#27ae60", "#8e44ad", "#d35400", "#16a085"]
    for i, (val, m) in enumerate(maps):
        label = "Table I" if val is None else f"{fam_name} = {val:g}"
        if i == 0 and val is not None:
            label += " (Table I)" if val == getattr(base, fam_name) else " (shaded)"
        ax.contour(V, F, m.margin, levels=[0.0], colors=[colors[i % len(colors)]], linewidths=1.8)
        ax.plot([], [], color=colors[i % len(colors)], lw=1.8, label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("drive speed $v_s$ (µm/s)")
    ax.set_ylabel("normal force $F_n$ (mN)")
    ax.fill_between([], [], color="#f6c9b5", label="unstable (base)")
    ax.fill_between([], [], color="#d9d9d9", label=r"$\partial F_f/\partial v_s > 0$ (base)")
    ax.plot([], [], "k:", lw=0.8, label="depth = film or R")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.9)


def plot_stability_map(path: str, base: Parameters, maps, fam_name, title: str | None = None):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=120)
    _draw_map(ax, base, maps, fam_name)
    ax.set_title(title or "linear stability of steady sliding, Eq. (26)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


FIG8_FAMILIES = {
    "fig8a": ("R", [2e-6, 4e-6, 8e-6, 16e-6], "(a) influence of the tip radius R (m)"),
    "fig8b": ("k_l", [8.0, 137.0, 1000.0], "(b) influence of the spring constant k_l (N/m)"),
    "fig8c": ("sigma0", [35e6, 70e6, 140e6], "(c) influence of the yield stress σ0 (Pa)"),
    "fig8d": ("eta", [10e6, 20e6, 40e6], "(d) influence of the viscosity η (Pa s)"),
}


def fig7(path: str, p: Parameters | None = None):
    """Steady friction force against drive speed for several loads, Eq. (28)."""
    from ..physics.steady import steady_state

    p = p or Parameters()
    plt = pyplot()
    v = np.geomspace(1e-9, 1e-2, 600)
    fig, ax = plt.subplots(figsize=(6.4, 4.6), dpi=120)
    for fn in (0.5e-3, 1e-3, 2e-3, 4e-3, 7.2e-3, 15e-3):
        st = steady_state(p, fn, v)
        (line,) = ax.plot(v * UM_S, st.friction_force * MN, label=f"$F_n$ = {fn * MN:g} mN")
        weak = st.dF_dv < 0
        ax.plot(v[weak] * UM_S, st.friction_force[weak] * MN, color=line.get_color(), lw=3.5, alpha=0.35)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("drive speed $v_s$ (µm/s)")
    ax.set_ylabel("steady friction force $F_f$ (mN)")
    ax.set_title("Fig. 7: steady sliding, Eq. (28); thick: velocity weakening", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, which="major", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def fig8(path: str, key: str, p: Parameters | None = None, points=(300, 240)):
    from ..physics.stability import NORMAL_FORCE_RANGE, stability_map

    p = p or Parameters()
    name, values, title = FIG8_FAMILIES[key]
    v = np.geomspace(1e-8, 1e-3, points[0])
    f = np.geomspace(*NORMAL_FORCE_RANGE, points[1])
    # The Table I member comes first: it is the shaded one.
    base_value = getattr(p, name)
    values = [base_value] + [x for x in values if x != base_value]
    maps = [(val, stability_map(p.with_(**{name: val}), v, f)) for val in values]
    return plot_stability_map(path, p, maps, name, title=f"Fig. 8{title}")


#: Fig. 9: phase portraits {x1, z} around (7.2 mN, 28 um/s), one parameter varied per panel
FIG9_PANELS = (
    ("k_l", "k_l (N/m)", (100.0, 137.0, 200.0)),
    ("R", "R (µm)", (3e-6, 4e-6, 6e-6)),
    ("drive_speed", "v_s (µm/s)", (20e-6, 28e-6, 40e-6)),
    ("normal_force", "F_n (mN)", (5e-3, 7.2e-3, 10e-3)),
)
#: Fig. 10: F_l(t) at 7.2 mN for three drive speeds, and at 28 um/s for three loads
FIG10_SPEEDS = (40e-6, 20e-6, 10e-6)
FIG10_LOADS = (1.5e-3, 3e-3, 7.2e-3)


def _fig9_run(key, value, duration):
    from ..trajectory import simulate

    p = Parameters()
    fn, vs = 7.2e-3, 28e-6
    if key == "normal_force":
        fn = value
    elif key == "drive_speed":
        vs = value
    else:
        p = p.with_(**{key: value})
    return simulate(p, fn, vs, duration, model="reduced", rtol=1e-8)


def _label(key, value):
    scale = {"k_l": 1.0, "R": 1e6, "drive_speed": UM_S, "normal_force": MN}[key]
    return f"{value * scale:g}"


def fig9(path: str, duration=20.0):
    """Phase portraits {x1, z} of Eq. (26): transient (thin) and the last half (thick)."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 8), dpi=110)
    for ax, (key, name, values) in zip(axes.flat, FIG9_PANELS):
        for value in values:
            tr = _fig9_run(key, value, duration)
            half = tr.time.size // 2
            (line,) = ax.plot(tr.penetration_depth * 1e6, tr.spring_extension * 1e6, lw=0.4, alpha=0.5)
            ax.plot(
                tr.penetration_depth[half:] * 1e6,
                tr.spring_extension[half:] * 1e6,
                lw=1.2,
                color=line.get_color(),
                label=f"{name.split(' ')[0]} = {_label(key, value)}",
            )
        ax.set_xlabel("depth z = $x_3$ (µm)")
        ax.set_ylabel("spring extension $x_1$ (µm)")
        ax.set_title(f"varying {name}", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle("Fig. 9: phase portraits of Eq. (26) around F_n = 7.2 mN, v_s = 28 µm/s", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def fig10(path: str, duration=20.0):
    """F_l(t) of Eq. (26): (a)-(c) 7.2 mN at 40, 20, 10 um/s; (d) 28 um/s at three loads."""
    from ..trajectory import analyse, simulate

    plt = pyplot()
    p = Parameters()
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), dpi=110, sharex=True)
    for ax, vs in zip(axes[:3], FIG10_SPEEDS):
        tr = simulate(p, 7.2e-3, vs, duration, model="reduced", rtol=1e-8)
        a = analyse(tr)
        ax.plot(tr.time, tr.lateral_force * MN, lw=0.7)
        ax.set_ylabel("$F_l$ (mN)")
        ax.set_title(f"F_n = 7.2 mN, v_s = {vs * UM_S:g} µm/s: {a['regime']}", fontsize=9)
    for fn in FIG10_LOADS:
        tr = simulate(p, fn, 28e-6, duration, model="reduced", rtol=1e-8)
        a = analyse(tr)
        axes[3].plot(tr.time, tr.lateral_force * MN, lw=0.7, label=f"{fn * MN:g} mN: {a['regime']}")
    axes[3].set_title("v_s = 28 µm/s", fontsize=9)
    axes[3].set_ylabel("$F_l$ (mN)")
    axes[3].set_xlabel("time (s)")
    axes[3].legend(fontsize=7, loc="upper right")
    fig.suptitle("Fig. 10: lateral force of Eq. (26), Table I parameters", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def paper_figures(folder: str, which=None):
    jobs = {"fig7": lambda path: fig7(path)}
    for key in FIG8_FAMILIES:
        jobs[key] = lambda path, key=key: fig8(path, key)
    jobs["fig9"] = lambda path: fig9(path)
    jobs["fig10"] = lambda path: fig10(path)
    unknown = set(which or []) - set(jobs)
    if unknown:
        raise LfaSimError(f"unknown figure(s) {sorted(unknown)}: expected some of {sorted(jobs)}")
    written = []
    for key, job in jobs.items():
        if which and key not in which:
            continue
        path = os.path.join(folder, f"{key}.png")
        job(path)
        written.append(path)
    return written


def trace_figure(path: str, tr, title: str = ""):
    """F_l(t), z(t) and the F_l-z phase portrait of a trajectory (as Figs. 6 and 9)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8), dpi=110)
    axes[0].plot(tr.time, tr.lateral_force * MN, lw=0.8)
    axes[0].set_xlabel("time (s)")
    axes[0].set_ylabel("lateral force $F_l$ (mN)")
    axes[1].plot(tr.time, tr.penetration_depth * 1e6, lw=0.8, color="#c0392b")
    axes[1].set_xlabel("time (s)")
    axes[1].set_ylabel("depth z (µm)")
    half = tr.time.size // 2
    axes[2].plot(tr.penetration_depth[half:] * 1e6, tr.lateral_force[half:] * MN, lw=0.8, color="#27ae60")
    axes[2].set_xlabel("depth z (µm)")
    axes[2].set_ylabel("$F_l$ (mN)")
    axes[2].set_title("second half: limit cycle", fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def instrument_figure(path: str, data: dict, title: str = ""):
    """Fig. 6 from the instrument's channels: F_l(t), the depth z(t), and F_l against z."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), dpi=110)
    t = data["time"]
    axes[0].plot(t, data["lateral_force"] * MN, lw=0.6)
    axes[0].set_xlabel("time (s)")
    axes[0].set_ylabel("lateral force $F_l$ (mN)")
    axes[1].plot(t, data["depth"] * 1e6, lw=0.6, color="#c0392b")
    axes[1].set_xlabel("time (s)")
    axes[1].set_ylabel("depth z (µm)")
    axes[1].set_title("piezo extension less the normal deflection", fontsize=8)
    axes[2].plot(data["depth"] * 1e6, data["lateral_force"] * MN, lw=0.4, color="#27ae60")
    axes[2].set_xlabel("depth z (µm)")
    axes[2].set_ylabel("$F_l$ (mN)")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
