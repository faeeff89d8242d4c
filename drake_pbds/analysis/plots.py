"""PNG figures of a run and of the pure S^2 DS (the paper's Fig. 4a-c).

Every function takes plain arrays and a file path, writes one PNG and
returns the path. Figures are made with ``matplotlib.figure.Figure``
directly (no pyplot, no GUI backend), so they work headless whatever
``MPLBACKEND`` says.

    fig4a  ds_fan           trajectories of the S^2 DS from a fan of initial
                            velocities over the potential k d^2 / 2
    fig4b  position_velocity x, y, z of the tool point and their rates
    fig4c  tracking         tool point (dashed) against the S^2 DS (solid)
           torques          joint torques against their limits
           joints           joint positions against their limits
           step_time        histogram of the controller's step time
           body_clearance   each body's clearance per kind of pair (ball, world, self)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: F401  (registers "3d")

from drake_pbds.core import Sphere

AXES = ("x", "y", "z")
DPI = 110
EE_STYLE = dict(color="tab:orange", ls="--", lw=1.8)
DS_STYLE = dict(color="tab:blue", ls="-", lw=1.4)


def _save(fig: Figure, path) -> Path:
    path = Path(path)
    fig.savefig(path, dpi=DPI)
    return path


def position_velocity(t, p, v, goal, path, title: str = "") -> Path:
    """Paper Fig. 4b: x, y, z position (top) and velocity (bottom) of the
    tool point against time, the goal's coordinates dashed (if it has one)."""
    fig = Figure(figsize=(11, 5.6), layout="constrained")
    axs = fig.subplots(2, 3, sharex=True)
    for k, name in enumerate(AXES):
        ax = axs[0, k]
        ax.plot(t, p[:, k], color="tab:blue", lw=1.6, label="end effector")
        if goal is not None:
            ax.axhline(goal[k], color="tab:green", ls="--", lw=1.2, label="goal")
        ax.set_ylabel(f"{name} [m]")
        ax.set_title(f"position {name}")
        ax.grid(alpha=0.3)
        ax = axs[1, k]
        ax.plot(t, v[:, k], color="tab:red", lw=1.6, label="end effector")
        ax.axhline(0.0, color="0.4", lw=0.8)
        ax.set_ylabel(f"d{name}/dt [m/s]")
        ax.set_xlabel("time [s]")
        ax.set_title(f"velocity {name}")
        ax.grid(alpha=0.3)
    axs[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(title or "End-effector position and velocity (paper Fig. 4b)")
    return _save(fig, path)


def tracking(t, p, ref_t, ref_p, rmse: dict, path, title: str = "",
             ds_label: str = "S$^2$ DS") -> Path:
    """Paper Fig. 4c: per axis, the tool point (dashed) against the pure DS
    (``ds_label``: the S^2 DS, or a tree's task-space DS) from the same
    initial state (solid), the RMSE in the legend; bottom: the distance
    between the two."""
    fig = Figure(figsize=(8.5, 9), layout="constrained")
    axs = fig.subplots(4, 1, sharex=True)
    idx = np.minimum(np.searchsorted(t, ref_t - 1e-9), len(t) - 1)
    for k, name in enumerate(AXES):
        ax = axs[k]
        ax.plot(ref_t, ref_p[:, k], label=ds_label, **DS_STYLE)
        ax.plot(t, p[:, k], label=f"end effector (RMSE {1e3 * rmse[name]:.3g} mm)", **EE_STYLE)
        ax.set_ylabel(f"{name} [m]")
        ax.ticklabel_format(axis="y", useOffset=False)  # a held coordinate reads as itself
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    err_mm = 1e3 * np.linalg.norm(p[idx] - ref_p, axis=1)
    ax = axs[3]
    ax.plot(ref_t, err_mm, color="tab:purple", lw=1.4, label=f"|end effector - {ds_label}|")
    ax.set_ylabel("tracking error [mm]")
    ax.set_xlabel("time [s]")
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.suptitle(title or f"End-effector tracking of the {ds_label} (paper Fig. 4c)")
    return _save(fig, path)


def _joint_grid(n: int, title: str):
    cols = 2
    rows = (n + cols - 1) // cols
    fig = Figure(figsize=(10, 2.0 * rows + 0.8), layout="constrained")
    axs = fig.subplots(rows, cols, sharex=True, squeeze=False).reshape(-1)
    for ax in axs[n:]:
        ax.set_visible(False)
    for ax in axs[max(0, n - cols):n]:
        ax.xaxis.set_tick_params(labelbottom=True)
        ax.set_xlabel("time [s]")
    fig.suptitle(title)
    return fig, axs


def torques(t, tau, tau_max, path, title: str = "") -> Path:
    """Joint torques (one panel per joint) against their +-limits."""
    tau = np.asarray(tau)
    n = tau.shape[1]
    fig, axs = _joint_grid(n, title or "Joint torques against their limits")
    for j in range(n):
        ax = axs[j]
        lim = float(tau_max[j])
        ax.plot(t, tau[:, j], color="tab:blue", lw=1.3, label="torque")
        ax.axhline(lim, color="tab:red", ls="--", lw=1.0, label="limit")
        ax.axhline(-lim, color="tab:red", ls="--", lw=1.0)
        ax.set_ylim(-1.15 * lim, 1.15 * lim)
        peak = 100.0 * np.max(np.abs(tau[:, j])) / lim
        ax.set_ylabel(f"tau{j + 1} [N m]")
        ax.set_title(f"joint {j + 1}: peak {peak:.0f} % of {lim:g} N m", fontsize=9)
        ax.grid(alpha=0.3)
    axs[0].legend(loc="upper right", fontsize=8)
    return _save(fig, path)


def joints(t, q, q_min, q_max, path, title: str = "") -> Path:
    """Joint positions (one panel per joint) against their limits."""
    q = np.asarray(q)
    n = q.shape[1]
    fig, axs = _joint_grid(n, title or "Joint positions against their limits")
    for j in range(n):
        ax = axs[j]
        lo, hi = float(q_min[j]), float(q_max[j])
        ax.plot(t, q[:, j], color="tab:blue", lw=1.3, label="position")
        ax.axhline(lo, color="tab:red", ls="--", lw=1.0, label="limits")
        ax.axhline(hi, color="tab:red", ls="--", lw=1.0)
        pad = 0.08 * (hi - lo)
        ax.set_ylim(lo - pad, hi + pad)
        margin = float(np.min(np.minimum(q[:, j] - lo, hi - q[:, j])))
        ax.set_ylabel(f"q{j + 1} [rad]")
        ax.set_title(f"joint {j + 1}: closest {margin:.2f} rad from a limit", fontsize=9)
        ax.grid(alpha=0.3)
    axs[0].legend(loc="upper right", fontsize=8)
    return _save(fig, path)


def step_time(step_us, path, title: str = "") -> Path:
    """Histogram of the controller's wall time per update (PBDS + QP)."""
    s = np.asarray(step_us, float)
    s = s[np.isfinite(s) & (s > 0)]
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.subplots()
    if s.size:
        med, p99 = np.median(s), np.percentile(s, 99)
        top = min(float(s.max()), 3.0 * p99)  # the bulk, not the first-step outliers
        shown = s[s <= top]
        ax.hist(shown, bins=60, color="tab:blue", alpha=0.8)
        ax.axvline(med, color="tab:green", lw=1.6, label=f"median {med:.0f} us")
        ax.axvline(p99, color="tab:red", lw=1.6, ls="--", label=f"p99 {p99:.0f} us")
        hidden = s.size - shown.size
        extra = f"; {hidden} above {top:.0f} us not shown (max {s.max():.0f} us)" if hidden else ""
        ax.set_title(f"{s.size} updates{extra}", fontsize=9)
        ax.legend(loc="upper right")
    ax.set_xlabel("controller step time, PBDS + QP [us]")
    ax.set_ylabel("updates")
    ax.grid(alpha=0.3)
    fig.suptitle(title or "Controller step time (wall clock)")
    return _save(fig, path)


KIND_TITLES = {"ball": "to the nearest ball", "world": "to the world's models",
               "self": "to the robot's other links", "camera": "to the camera's points"}


def body_clearance(t, kinds: dict, names, d_min, path, title: str = "",
                   hard: bool = True, avoided=("ball",)) -> Path:
    """One panel per kind of pair (``kinds``: kind -> (T, B) m, shown in
    mm): each body's (``names``) clearance over time, the margin ``d_min``
    dashed (the hard rows' where ``hard`` and the kind is ``avoided``, else
    for comparison) and contact (0) solid."""
    fig = Figure(figsize=(11, 3.2 + 2.6 * len(kinds)), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(kinds), 1, sharex=True, squeeze=False)[:, 0])
    colors = colormaps["tab10"]
    for ax, (kind, d) in zip(axes, kinds.items()):
        nearest = np.asarray(d, float) * 1e3
        for k, name in enumerate(names):
            ax.plot(t, nearest[:, k], color=colors(k % 10), lw=1.5,
                    label=f"{name} (min {nearest[:, k].min():.1f} mm)")
        state = ("not avoided" if kind not in avoided else
                 "hard rows on" if hard else "hard rows off")
        ax.axhline(d_min * 1e3, color="k", ls="--", lw=1.2,
                   label=f"d_min {d_min * 1e3:g} mm ({state})")
        ax.axhline(0.0, color="0.3", lw=2.0, label="contact")
        ax.set_ylim(min(-5.0, nearest.min() - 5.0), min(max(nearest.max(), 50.0), 300.0))
        ax.set_ylabel("clearance [mm]")
        ax.set_title(f"{kind}: each body's clearance {KIND_TITLES.get(kind, '')}", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title or "Clearance of each body to the obstacles")
    return _save(fig, path)


# -- Fig. 4a -------------------------------------------------------------------
def _sphere_grid(center, radius, n=60):
    u = np.linspace(0.0, 2.0 * np.pi, 2 * n)
    w = np.linspace(0.0, np.pi, n)
    X = np.outer(np.cos(u), np.sin(w))
    Y = np.outer(np.sin(u), np.sin(w))
    Z = np.outer(np.ones_like(u), np.cos(w))
    return (center[0] + radius * X, center[1] + radius * Y, center[2] + radius * Z)


def _cap_boundary(center, radius, direction, rho, n=80, lift=1.01):
    phi = np.linspace(0.0, 2.0 * np.pi, n)
    return Sphere(center, radius).geodesic_circle(direction, rho, phi, lift)


FIG4A_TILT_DEG = 35.0
END_ON = np.cos(np.radians(25.0))  # an axis within 25 degrees of the line of sight


def _fig4a_view(s0, g) -> np.ndarray:
    """Unit vector from the sphere's centre towards the viewer of Fig. 4a
    (``s0``, ``g``: unit directions of start and goal).

    From the middle of start and goal, tilted by FIG4A_TILT_DEG upwards
    towards the normal of their great circle's plane: seen along that plane
    the great circle (the path from rest without obstacles in the way)
    would be a straight chord, seen along its normal the sphere's outline,
    where every path and obstacle near it would be drawn edge-on."""
    mid = s0 + g
    mid = mid / np.linalg.norm(mid) if np.linalg.norm(mid) > 1e-9 else g
    normal = np.cross(s0, g)
    if np.linalg.norm(normal) < 1e-9:  # start and goal (anti)podal: no plane
        return mid
    normal = normal / np.linalg.norm(normal)
    normal = -normal if normal[2] < 0 else normal
    tilt = np.radians(FIG4A_TILT_DEG)
    return np.cos(tilt) * mid + np.sin(tilt) * normal


def _potential_grid(c, radius, g, stiffness, potential, view):
    """The sphere's grid (X, Y, Z), the attractor's potential phi on it and
    the geodesic distance d to the goal, and which points face the viewer."""
    X, Y, Z = _sphere_grid(c, radius)
    U = np.stack([X - c[0], Y - c[1], Z - c[2]], axis=-1) / radius
    cos = np.clip(U @ g, -1.0, 1.0)
    d = radius * np.arccos(cos)
    phi = stiffness * (0.5 * d * d if potential == "geodesic" else radius**2 * (1.0 - cos))
    return (X, Y, Z), phi, d, (U @ view) > 0.0


def _draw_caps(ax, front, c, radius, g, d_vis, obstacle_centers, obstacle_radii) -> None:
    """Iso-potential lines (geodesic circles around the goal) and the
    obstacles, red."""
    for rho in np.linspace(0.0, d_vis, 7)[1:-1]:
        ring = front(_cap_boundary(c, radius, g, float(rho), lift=1.004))
        ax.plot(*ring.T, color="white", lw=0.6, ls=":", alpha=0.8, zorder=1)
    for i, (oc, rho) in enumerate(zip(obstacle_centers, obstacle_radii)):
        ring = front(_cap_boundary(c, radius, np.asarray(oc) - c, float(rho)))
        ax.plot(*ring.T, color="red", lw=2.2, zorder=3, label="obstacle" if i == 0 else None)
        fill = Poly3DCollection([_cap_boundary(c, radius, np.asarray(oc) - c, float(rho))],
                                facecolor=(1.0, 0.1, 0.1, 0.55), edgecolor="none", zorder=2)
        ax.add_collection3d(fill)


def _draw_paths(ax, front, lift, trajectories, nominal, start, goal) -> None:
    """The fan (autumn colours), the path from rest (black), start and goal."""
    fan = colormaps["autumn"]
    for i, p in enumerate(trajectories):
        q = front(lift(p))
        ax.plot(*q.T, color=fan(0.35 + 0.65 * i / max(len(trajectories) - 1, 1)), lw=1.3, zorder=4,
                label="from a fan of initial velocities" if i == 0 else None)
    if nominal is not None:
        q = front(lift(nominal))
        ax.plot(*q.T, color="black", lw=2.2, zorder=5, label="from rest")
    ax.scatter(*lift(start), s=60, color="tab:blue", edgecolor="k", zorder=6, label="start",
               depthshade=False)
    ax.scatter(*lift(goal), s=140, marker="*", color="gold", edgecolor="k", zorder=6,
               label="goal", depthshade=False)


def _look_along(ax, view, c, radius) -> None:
    """The camera along ``view``, the sphere's cube in the box; the tick
    labels of an axis seen end on left out."""
    elev = np.degrees(np.arcsin(np.clip(view[2], -1, 1)))
    azim = np.degrees(np.arctan2(view[1], view[0]))
    ax.view_init(elev=elev, azim=azim)
    lim = radius * 1.05
    ax.set_xlim(c[0] - lim, c[0] + lim)
    ax.set_ylim(c[1] - lim, c[1] + lim)
    ax.set_zlim(c[2] - lim, c[2] + lim)
    ax.set_box_aspect((1, 1, 1))
    for k, (axis, name) in enumerate(zip((ax.xaxis, ax.yaxis, ax.zaxis), AXES)):
        if abs(view[k]) > END_ON:  # seen end on: its tick labels would pile up
            axis.set_ticklabels([])
        else:
            axis.set_label_text(f"{name} [m]")


def ds_fan(center, radius, goal, start, stiffness, obstacle_centers, obstacle_radii,
           trajectories, path, nominal=None, title: str = "",
           potential: str = "geodesic") -> Path:
    """Paper Fig. 4a: trajectories of the pure S^2 DS from a fan of initial
    velocities at the start, over the colour map of the attractor's
    potential k y: y = d^2 / 2 (``"geodesic"``, d the geodesic distance to
    the goal) or |p - goal|^2 / 2 (``"chordal"``), obstacles red.

    ``trajectories``: list of (N, 3) point arrays; ``nominal``: the one from
    rest, drawn thicker."""
    c = np.asarray(center, float)
    g = (np.asarray(goal, float) - c) / radius
    s0 = (np.asarray(start, float) - c) / radius
    view = _fig4a_view(s0, g)
    (X, Y, Z), phi, d, visible = _potential_grid(c, radius, g, stiffness, potential, view)
    cmap = colormaps["viridis"]
    norm = Normalize(vmin=0.0, vmax=float(phi[visible].max() if visible.any() else phi.max()))

    fig = Figure(figsize=(8.5, 7.5), layout="constrained")
    ax = fig.add_subplot(projection="3d", computed_zorder=False)
    ax.plot_surface(X, Y, Z, facecolors=cmap(np.clip(norm(phi), 0.0, 1.0)), rstride=1,
                    cstride=1, linewidth=0, antialiased=False, shade=False, alpha=0.9, zorder=0)

    # draw only what faces the viewer (mplot3d has no depth test between artists)
    def front(p):
        p = np.asarray(p, float)
        return np.where((((p - c) / radius) @ view)[:, None] > -0.05, p, np.nan)

    d_vis = float(d[visible].max()) if visible.any() else float(d.max())
    _draw_caps(ax, front, c, radius, g, d_vis, obstacle_centers, obstacle_radii)
    lift = lambda p: c + 1.012 * (np.asarray(p, float) - c)  # noqa: E731
    _draw_paths(ax, front, lift, trajectories, nominal, start, goal)
    _look_along(ax, view, c, radius)
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.7, pad=0.08,
                 label=("potential k d$^2$/2" if potential == "geodesic" else
                        "potential k |p - goal|$^2$/2") + " [m$^2$/s$^2$] (dotted: iso-lines)")
    ax.legend(loc="upper left", fontsize=8)
    fig.suptitle(title or "Pullback DS on S$^2$ (paper Fig. 4a)")
    return _save(fig, path)
