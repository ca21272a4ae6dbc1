"""PNG figures of a run in the spirit of the paper's Fig. 2-10 (m and deg)."""
from __future__ import annotations

import os

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(sc) -> str:
    return f"{sc.controller} / {sc.observer} ({sc.tuning} tuning, {sc.plant} plant, case {sc.case})"


def plot_run(log, out_dir: str) -> list[str]:
    """Depth, pitch, elevator, estimates vs truth (Fig. 2-3) and wave loads (Fig. 10)."""
    plt = _plt()
    os.makedirs(out_dir, exist_ok=True)
    sc = log.scenario
    t = log.t
    paths = []

    def save(fig, name):
        path = os.path.join(out_dir, name)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    fig, ax = plt.subplots(figsize=(8, 3.5))
    # The sea: mean surface z = 0, the free surface over the CB (/auv/sea_surface)
    # and the hull's broached intervals (any part above the local surface), shaded.
    sea = getattr(log, "sea_surface", None)
    if sea is not None and np.any(np.isfinite(sea)):
        ax.fill_between(t, sea, np.nanmin(sea) - 0.3, color="tab:cyan", alpha=0.25, lw=0, label="air (above the sea)")
        ax.plot(t, sea, color="tab:cyan", lw=0.8, label="sea surface over the vehicle")
    ax.axhline(0.0, color="tab:blue", lw=0.8, ls=":", label="mean surface z = 0")
    try:
        from .metrics import surface_mask
        b = surface_mask(log)
    except (ValueError, AttributeError):
        b = None
    if b is not None and b.any():
        edges = np.flatnonzero(np.diff(np.r_[0, b.astype(int), 0]))
        for i, (a, e) in enumerate(zip(edges[::2], edges[1::2])):
            ax.axvspan(t[a], t[min(e, len(t) - 1)], color="r", alpha=0.2, lw=0,
                       label="broached" if i == 0 else None)
    ax.plot(t, log.x[:, 2], label="depth z")
    if getattr(log, "z_ref_used", None) is not None and sc.depth_ref_rate > 0:
        ax.plot(t, log.z_ref_used, color="k", lw=0.8, ls="-.", label="ramped reference")
    ax.axhline(sc.z_ref, color="k", ls="--", lw=0.8, label="reference")
    ax.axhspan(sc.z_ref - 0.05, sc.z_ref + 0.05, color="g", alpha=0.15, label="±0.05 m")
    ax.invert_yaxis()
    ax.set(xlabel="time (s)", ylabel="depth (m, down)", title="Depth — " + _label(sc))
    ax.legend(loc="best", fontsize=7, ncol=2)
    save(fig, "depth.png")

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, np.degrees(log.x[:, 3]), label="pitch θ")
    ax.axhline(sc.theta_ref_deg, color="k", ls="--", lw=0.8, label="reference")
    ax.set(xlabel="time (s)", ylabel="pitch (deg, nose up)", title="Pitch — " + _label(sc))
    ax.legend(loc="best", fontsize=8)
    save(fig, "pitch.png")

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, np.degrees(log.delta_cmd), label="command", lw=1.0)
    ax.plot(t, np.degrees(log.delta), label="applied", lw=1.0, ls="--")
    for s in (30, -30):
        ax.axhline(s, color="r", lw=0.8, ls=":")
    ax.set(xlabel="time (s)", ylabel="elevator δ (deg)", title="Elevator — " + _label(sc))
    ax.legend(loc="best", fontsize=8)
    save(fig, "elevator.png")

    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for ax, i, name, unit, scale in ((axes[0], 0, "heave w", "m/s", 1.0), (axes[1], 1, "pitch rate q", "deg/s", 180 / np.pi)):
        ax.plot(t, log.x[:, i] * scale, label="true")
        ax.plot(t, log.xhat[:, i] * scale, label=f"estimate ({sc.observer})", ls="--")
        ax.set(ylabel=f"{name} ({unit})")
        ax.legend(loc="best", fontsize=8)
    axes[1].set(xlabel="time (s)")
    axes[0].set_title("Unmeasured states and their estimates (cf. Fig. 2-3)")
    save(fig, "estimates.png")

    if np.any(log.wave != 0):
        fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        axes[0].plot(t, log.wave[:, 0])
        axes[0].set(ylabel="Z_wave (N)", title=f"Wave force and moment (Hs {sc.Hs} m, β {sc.beta_deg}°; cf. Fig. 10)")
        axes[1].plot(t, log.wave[:, 1])
        axes[1].set(xlabel="time (s)", ylabel="M_wave (N m)")
        save(fig, "waves.png")
    return paths


def plot_compare(logs: dict, out_path: str, what: str = "depth") -> str:
    """Overlay several runs (e.g. MPC-NMOL vs NMPC, Fig. 4-9)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for name, log in logs.items():
        if what == "depth":
            ax.plot(log.t, log.x[:, 2], label=name)
        elif what == "pitch":
            ax.plot(log.t, np.degrees(log.x[:, 3]), label=name)
        else:
            ax.plot(log.t, np.degrees(log.delta), label=name)
    unit = {"depth": "depth (m, down)", "pitch": "pitch (deg)", "elevator": "elevator δ (deg)"}[what]
    if what == "depth":
        ax.invert_yaxis()
    ax.set(xlabel="time (s)", ylabel=unit)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    os.makedirs(os.path.dirname(out_path) or ".", exist_ok=True)
    fig.savefig(out_path, dpi=110)
    plt.close(fig)
    return out_path
