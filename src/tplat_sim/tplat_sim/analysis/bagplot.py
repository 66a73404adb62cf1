"""Plot a rig bag: DEA voltages, currents, lengths and the platform pose over time.

Reads any tplat bag (live or simulated) without ROS. Voltages and currents are
drawn as per-block envelopes (min/max) with the low-frequency actuation voltage
from the ground truth, so that 10 kHz data stays readable over tens of seconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tplat_sensing.bag.reader import BagReader
from tplat_sensing.fileio import atomic_savefig


def load_series(bag: str | Path, ns: str = "tplat") -> dict[str, np.ndarray]:
    """Time series of a bag (times in s from the first sample block)."""
    pre = f"/{ns.strip('/')}/" if ns.strip("/") else "/"
    reader = BagReader(bag)
    blocks, truth, cam_pose, cam_len = [], [], [], []
    for m in reader.messages():
        if m.topic == pre + "amplifier/samples":
            d = m.decode()
            n = int(d["samples_per_channel"])
            v = d["voltage"].reshape(2, n)
            i = d["current"].reshape(2, n)
            blocks.append((d["header"]["stamp_ns"], v.min(1), v.max(1), i.min(1), i.max(1)))
        elif m.topic == pre + "ground_truth/state":
            d = m.decode()
            truth.append(
                (d["header"]["stamp_ns"], *d["q"], *d["dea_length"], *d["actuation_voltage"], *d["capacitance"])
            )
        elif m.topic == pre + "camera/pose":
            d = m.decode()
            o = d["orientation"]
            cam_pose.append((d["header"]["stamp_ns"], d["position"][0], d["position"][1], 2 * np.arctan2(o[2], o[3])))
        elif m.topic == pre + "camera/dea_lengths":
            d = m.decode()
            cam_len.append((d["header"]["stamp_ns"], *d["pivot_distance"]))
    if not blocks and not truth:
        raise ValueError(f"{bag}: no {pre}amplifier/samples or {pre}ground_truth/state messages")
    t0 = blocks[0][0] if blocks else truth[0][0]
    out: dict[str, np.ndarray] = {}
    if blocks:
        out["block_t"] = (np.array([b[0] for b in blocks]) - t0) / 1e9
        for k, name in enumerate(("v_min", "v_max", "i_min", "i_max"), start=1):
            out[name] = np.array([b[k] for b in blocks])
    if truth:
        a = np.array(truth, dtype=float)
        out["truth_t"] = (a[:, 0] - t0) / 1e9
        out["q"], out["l_de"], out["v_act"], out["cap"] = a[:, 1:4], a[:, 4:6], a[:, 6:8], a[:, 8:10]
    if cam_pose:
        a = np.array(cam_pose, dtype=float)
        out["cam_t"], out["cam_q"] = (a[:, 0] - t0) / 1e9, a[:, 1:4]
    if cam_len:
        a = np.array(cam_len, dtype=float)
        out["camlen_t"], out["cam_pivot"] = (a[:, 0] - t0) / 1e9, a[:, 1:3]
    return out


def plot_bag(bag: str | Path, png: str | Path, ns: str = "tplat") -> Path:
    """Write a 6-row overview PNG: voltages, currents, DEA lengths, q_x, q_y, alpha."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = load_series(bag, ns)
    fig, ax = plt.subplots(6, 1, figsize=(11, 13), sharex=True)
    colors = ("tab:blue", "tab:red")
    for j in range(2):
        if "block_t" in s:
            ax[0].fill_between(s["block_t"], s["v_min"][:, j] / 1e3, s["v_max"][:, j] / 1e3, color=colors[j], alpha=0.3,
                               lw=0, label=f"DEA {j + 1} measured (block min/max)")  # fmt: skip
            ax[1].fill_between(s["block_t"], s["i_min"][:, j] * 1e3, s["i_max"][:, j] * 1e3, color=colors[j], alpha=0.3,
                               lw=0, label=f"DEA {j + 1} measured (block min/max)")  # fmt: skip
        if "truth_t" in s:
            ax[0].plot(
                s["truth_t"], s["v_act"][:, j] / 1e3, color=colors[j], lw=1, label=f"DEA {j + 1} actuation (truth)"
            )
            ax[2].plot(s["truth_t"], s["l_de"][:, j] * 1e3, color=colors[j], lw=1, label=f"l_DE{j + 1} (truth)")
        if "camlen_t" in s:
            ax[2].plot(s["camlen_t"], s["cam_pivot"][:, j] * 1e3, ".", color=colors[j], ms=1.5,
                       label=f"camera pivot distance {j + 1}")  # fmt: skip
    labels = ("$q_x$ [mm]", "$q_y$ [mm]", r"$\alpha$ [deg]")
    scales = (1e3, 1e3, 180 / np.pi)
    for k in range(3):
        if "truth_t" in s:
            ax[3 + k].plot(s["truth_t"], s["q"][:, k] * scales[k], "k-", lw=1, label="truth")
        if "cam_t" in s:
            ax[3 + k].plot(s["cam_t"], s["cam_q"][:, k] * scales[k], ".", color="tab:green", ms=1.5, label="camera")
        ax[3 + k].set_ylabel(labels[k])
    ax[0].set_ylabel("voltage [kV]")
    ax[1].set_ylabel("current [mA]")
    ax[2].set_ylabel("length [mm]")
    ax[-1].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7, loc="upper right", ncol=2)
    fig.suptitle(f"{Path(bag).name}: amplifier samples, DEA lengths and pose")
    fig.tight_layout()
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, png, dpi=100)
    plt.close(fig)
    return png
