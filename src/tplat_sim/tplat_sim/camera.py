"""Camera-tracking stub (thesis sec. 4.3.2): what the 120 fps optical tracking gave.

It samples the plant's 1 kHz ground-truth stream at the frame times (linear
interpolation), and adds tracking noise to the pose and to the pivot-to-pivot
distance of each DEA (image scale about 0.2 mm per pixel). Frames are dropped
at random, and each is delivered ``latency`` after its capture. The same class
serves ``tplat sim`` (fed by the simulator) and the live camera node (fed by
``ground_truth/state`` messages). Both give the same frames for the same seed.
Its output is ground truth for evaluation and calibration only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.models import tplatform as tp
from tplat_sensing.params import TPlatformParams

F64 = NDArray[np.float64]


@dataclass
class Frames:
    t: F64  # capture times [s] of delivered frames
    q: F64  # (m, 3) tracked pose [m, m, rad]
    pivot_distance: F64  # (m, 2) tracked ||p_j - d_j|| [m]
    q_true: F64  # (m, 3) true pose at capture
    dropped: int


_NO_FRAMES = Frames(np.empty(0), np.empty((0, 3)), np.empty((0, 2)), np.empty((0, 3)), 0)


class CameraStub:
    """Feed it consecutive truth samples; it returns the frames captured in between."""

    def __init__(self, cfg, params: TPlatformParams, seed: int) -> None:
        self.cfg = cfg
        self.params = params
        self.rng = np.random.default_rng([seed, 2])
        self.next_frame = 0
        self._last_t: float | None = None
        self._last_q: F64 | None = None

    def feed(self, t: F64, q: F64) -> Frames:
        """Truth samples (times t [s], poses q (n, 3)) in increasing time order."""
        t = np.asarray(t, float)
        q = np.asarray(q, float).reshape(-1, 3)
        if len(t) and self.next_frame / self.cfg.rate > t[-1] + 1e-12:  # no frame due: just remember the sample
            self._last_t, self._last_q = float(t[-1]), q[-1].copy()
            return _NO_FRAMES
        if self._last_t is not None:
            t = np.concatenate([[self._last_t], t])
            q = np.vstack([self._last_q, q])
        if len(t):
            self._last_t, self._last_q = float(t[-1]), q[-1].copy()
        times = []
        while len(t) and self.next_frame / self.cfg.rate <= t[-1] + 1e-12:
            tf = self.next_frame / self.cfg.rate
            if tf >= t[0] - 1e-12:
                times.append(tf)
            self.next_frame += 1
        if not times:
            return Frames(np.empty(0), np.empty((0, 3)), np.empty((0, 2)), np.empty((0, 3)), 0)
        tf = np.asarray(times)
        qt = np.column_stack([np.interp(tf, t, q[:, i]) for i in range(3)])
        m = len(tf)
        sig = self.cfg.position_sigma
        noise = np.empty((m, 5))
        dropped = np.empty(m, dtype=bool)
        for i in range(m):  # per frame, so the draws do not depend on how truth samples are batched
            noise[i] = self.rng.standard_normal(5)
            dropped[i] = self.rng.random() < self.cfg.drop_probability
        q_meas = qt + noise[:, :3] * np.array([sig, sig, math.sqrt(2) * sig / self.cfg.dot_baseline])
        dist = tp.pivot_distances(qt, self.params)
        dist_meas = dist + noise[:, 3:] * math.sqrt(2) * sig
        keep = ~dropped
        return Frames(tf[keep], q_meas[keep], dist_meas[keep], qt[keep], int(np.count_nonzero(dropped)))
