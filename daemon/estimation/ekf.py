"""Multi-rate EKF for the pose and the virtual model (issue 3, DESIGN.md §3).

State (9): pose p = (x, y, θ) in Σ_U, and the slip parameters of the kinematic track model

    ω = a Δ,    v_ox = k V̄ + b Δ,    v_oy = c Δ,        V̄ = (v_r + v_l)/2,  Δ = v_r − v_l,

plus the gyro's bias b_g and its scale-factor error s_g. (a, b, c) are the virtual model
divided through by its tread, a = 1/T̄, b = y_ō/T̄, c = −x_ō/T̄ (eq. 6 with ω = Δ/T̄), i.e.
the track ICRs of Pentzer et al. in a form where the body velocity is linear in the
parameters: no division by ω, nothing singular in straight driving (there the parameters
are unobservable and are simply held while their variance grows towards its prior); k
carries straight-line longitudinal slip.

Rates:
- every loop cycle the mean is integrated from the encoders' belt travel increments (so
  quantisation does not accumulate), and the pose rows of the Jacobian are accumulated in
  closed form (the transition has the block form [[A, B], [0, I]], closed under products);
- the covariance is propagated with that accumulated transition when a measurement comes or
  every `flush_every_steps` cycles: P ← Φ P Φᵀ + Q;
- each gyro sample corrects with z = (1 + s_g) a Δ̄ + b_g, Δ̄ the mean track speed
  difference over the IMU's own output interval (the IMU averages over that interval too):
  the mean of the drives' samples whose time of validity lies in it, so a late IMU sample or
  a late, missing or repeated drive sample does not change which motion it is compared with;
- each GNSS fix corrects the state of its time of validity (Larsen et al. 1998): the
  innovation is formed against the estimate stored for that time, and the gain uses the
  cross-covariance M P_s of now and then, M the product of the stored transitions, measurement
  updates included, since. A late fix costs one small product chain, not a re-run.

Fixes are χ²-gated (position and velocity separately); each rejection is counted, and after
`max_consecutive_rejections` position rejections in a row the filter re-anchors on the fix
(a real jump of the GNSS solution, not an outlier). The gyro is not gated: an innovation
beyond `gyro_inflation_probability` means the slip changed (a turn began), so the variance of
a (or of the bias, when not turning) grows until it fits; a hard gate there locked the gyro
out after one confident wrong tread. But for its first `track_spin_max_s` such a disagreement
is blamed on the belts: a track that spins on a stone counts travel the ground did not see,
and the interval's heading is taken from the gyro, θ += ((z − b_g)/(1 + s_g) − a Δ̄) δt,
with the slip parameters kept (gyrodometry, Borenstein & Feng 1996). Growing a's variance
there had a 2 cm spin pull T̄ half a metre off and the tracking error to 15–27 cm on
`realistic_rtk`.

The gyro's scale is a state because a MEMS gyro's is 0.5–2 % off (factory calibration is of
the bias), and z = a Δ̄ + b_g learns a(1 + s_g) as a: T̄ sits s_g short and the heading,
integrated from the belts as a Δ, turns s_g too fast against the fixes, which pull it back
only over seconds (a 30 s turning replay with a 2 % scale: T̄ 1.8 % short, heading 0.9° RMS
off). The bias cannot take it: s_g ω changes sign with the turn, and b_g walks slowly. On
the figure of eight that was 3.3 cm RMS tracking on `realistic_rtk` (1 % scale), 1.7 cm with
none. Gyro and belts alone cannot tell s_g from a; the fixes' heading over turns can (it
fixes a Δ, the gyro (1 + s_g) a Δ + b_g, and turns of changing rate separate s_g from b_g).
Its prior σ is `initial_gyro_scale_sigma`, also its variance cap, with no random walk (a
constant of the part); 0 takes the scale as exact, the filter as it was. The price is in
turns the fixes have not yet seen: a turn of φ leaves the heading σ_s φ uncertain, so a
pivot hands the heading to the fixes' noise; where the scale is exact (`rtk`) out_and_back
tracked 0.93 → 1.15 cm at σ 0.5 %, and 0.1 % already cost 0.1 cm.

Without fixes the filter dead-reckons with the learned parameters.

A fix of a lower solution than the best the receiver has given (RTK float after RTK fixed:
MAVLink fix types 5 and 6) opens a spell of that solution. A float's error is a bias the
whole spell shares (its ambiguities are not resolved), several times the σ the receiver
reports (F9P-class: 6 cm reported, 20 cm per axis true), so fusing it as it comes pulled the
estimate onto the bias: on `realistic_rtk`'s square_pivots a 40 cm float step was gated five
times, then re-anchored on, and the mission stopped 28.6 cm off. So the spell's frame is
re-anchored on the estimate instead: the first fix's position innovation is taken as the
spell's offset (only its velocity is fused: Doppler needs no ambiguities), and the spell's
later fixes are fused less that offset, their σ × `float_sigma_scale`. The float then holds
the estimate where the fixed solution left it, as a relative position, and the step back at
the spell's end is only what the estimate drifted in it. Of inflate, gate or re-anchor this
was measured best (the 7 paths of `crawlerd evaluate` × 2 seeds, a float every 33 s): σ
inflated alone (× 3.3, the true error) left the spell to the odometry, which drifted up to
12 cm in 8 s, and was re-anchored on twice at the return to fixed; re-anchored, the estimate
kept within 8.4 cm with no re-anchor of the state. Inflating the relative fixes too only
threw information away there (worst 9.9 cm at × 1.5, 12.2 cm at × 3.3), so the scale is 1;
it is for a receiver whose float wanders within a spell. Nor did widening the position's
variance at a spell's end by its first fix's σ² (the offset's error, which the relative
fixes share unseen) pay: worst 9.0 cm against 8.4 cm. The best solution seen is not
forgotten; before any fixed one the estimate shares the float's bias, so such fixes are
fused as they come.

Outputs: the body velocity follows from the state and this cycle's track speeds; the model
is (x_ō, y_ō, T̄) = (−c, b, 1)/a within the §4.3 limits, with its first-order covariance.
y_ō leaves out eq. 6's straight-slip term (k − 1) V̄/ω, which divides the small, poorly known
k − 1 by ω and made the closed loop worse; the accelerometer is not fused (its centripetal
term ω v_x carries less about v_x than the fixes do, against a 0.05 m/s² bias).

Why an EKF, and a hand-written one: on the same model and data filterpy's UKF gives the same
accuracy (the model is close to linear over a cycle) at 30 times the cost per cycle, and
filterpy's generic predict would spend more on the 1 kHz step than the whole budget; see
tests/compare_ukf.py. filterpy serves as that reference.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from daemon.core.kinematics import ModelLimits, VirtualModel
from daemon.estimation.interface import Estimate
from daemon.estimation.tuning import EstimatorTuning, FilterSettings, FilterTuning, ImuNoise
from drivers.ports.samples import (
    FIX_RTK_FIXED,
    FIX_RTK_FLOAT,
    BodyVelocity,
    GnssFix,
    ImuSample,
    Pose,
    TrackSample,
)

X, Y, TH, K, A, B, C, BG, SG = range(9)
N = 9
# Flat indices into Φ of the accumulated Jacobian terms, in the order of `_acc[:11]`.
_PHI_IDX = np.array([X * N + TH, Y * N + TH, X * N + K, Y * N + K, X * N + A, Y * N + A,
                     TH * N + A, X * N + B, Y * N + B, X * N + C, Y * N + C])
# Covariance snapshots for late fixes are kept this often; a fix uses the last one before its
# time of validity (its position prediction comes from the per-cycle history, exactly).
SLOT_EVERY_S = 0.02
# Below this track speed difference a surprising gyro reading is blamed on the bias, not a.
INFLATE_MIN_DELTA_MPS = 0.05
# Samples beyond these bounds are no measurement (the drivers' own limits are far inside):
# refused and counted in `inputs_rejected`. One NaN would poison the state for good, a NaN
# time of validity broke the history lookup, and an infinite heading makes math.cos raise.
MAX_INPUT_SPEED_MPS = 100.0
MAX_INPUT_RATE_RADPS = 100.0
MAX_INPUT_ACCEL_MPS2 = 1000.0
MAX_INPUT_DISTANCE_M = 1e9
# |s_g| is kept below this: (1 + s_g) divides the gyro's rate, and no part is 50 % off.
MAX_GYRO_SCALE_ERROR = 0.5
# A GNSS solution's rank, by its MAVLink fix type: RTK fixed over float over the rest (3D,
# DGPS, PPP: single-receiver solutions whose error the reported σ is meant to cover).
_FIX_RANK = {FIX_RTK_FIXED: 2, FIX_RTK_FLOAT: 1}


class VirtualModelFilter:
    """The EKF above; `step` once per loop cycle."""

    def __init__(self, settings: FilterSettings, limits: ModelLimits, imu: ImuNoise,
                 period_s: float, t0: float, pose: Pose,
                 initial_model: VirtualModel | None = None) -> None:
        s = settings
        m = initial_model or VirtualModel.ideal(limits.tread_m)
        self.period_s = period_s
        self.limits = limits
        self.a_bounds = (1.0 / (limits.max_tread_ratio * limits.tread_m),
                         1.0 / (limits.min_tread_ratio * limits.tread_m))
        self.x = [pose.x_m, pose.y_m, pose.theta_rad, 1.0, 1.0 / m.tread_m,
                  m.y_m / m.tread_m, -m.x_m / m.tread_m, 0.0, 0.0]
        tuning = FilterTuning.of(settings, imu)
        self._tune(tuning)
        pose_prior = np.array([s.initial_position_sigma_m, s.initial_position_sigma_m,
                               s.initial_heading_sigma_rad]) ** 2
        self.P = np.diag(np.concatenate([pose_prior, tuning.cap[K:]]))
        self._eye = np.eye(N)
        self._T = self._eye
        self._acc = [0.0] * 13
        self._steps = 0
        self._t_flush = t0
        self._track: tuple[float, float] | None = None  # (left, right) belt travel
        self._imu_ref: tuple[float, float, int] | None = None  # (t_s, Σ Δ, count) at the last
        self._imu_last: tuple[float, float, float] | None = None  # ... and its values
        self._imu_next: ImuSample | None = None  # came this cycle: P flushed in the next,
        self._imu_fuse: ImuSample | None = None  # ... and the gyro update in the one after
        self._corr = [0.0, 0.0, 0.0]
        self._untravelled = [0.0, 0.0]  # a spin's belt travel, until it is known to be one
        rows = max(2, round(s.history_s / period_s))
        self._rows: deque[tuple[float, ...]] = deque(maxlen=rows)
        # (t_s, Σ (v_r − v_l), count) over the drives' samples by their time of validity, one
        # row per new sample: the gyro's Δ̄ is the mean over the samples inside the IMU's
        # interval, not the belt travel of whatever samples the cycle that processes the IMU
        # sample holds (it arrives ms late; a drive sample can be stale or sampled up to a
        # period off its SYNC, which on a 5 ms interval was a 20-100 % error in Δ̄).
        self._speeds: deque[tuple[float, float, int]] = deque(maxlen=rows)
        self._slots: deque[tuple[float, np.ndarray, np.ndarray]] = deque(
            maxlen=max(2, round(s.history_s / SLOT_EVERY_S)))
        self._slots.append((t0, self.P, self._eye))
        self._consecutive = 0
        self._fixes: deque[GnssFix] = deque()
        self._fix_waited = False
        self._t_gnss = -math.inf
        self._covariances()
        self.model = self._model()
        self.gnss_accepted = 0
        self.gnss_rejected = 0
        self.gnss_rejected_offset_m = math.nan
        self.gnss_velocity_rejected = 0
        self.gnss_stale = 0
        self.gnss_resets = 0
        self.gnss_downgraded = 0  # fixes of a lower solution than the best seen: relative
        self._best_rank = 0
        self._spell_type: int | None = None
        self._spell_offset = (0.0, 0.0)
        self.gyro_rejected = 0
        self.gyro_inflations = 0
        self.gyro_repeats = 0
        self.gyro_spins = 0
        self._disagree_since: float | None = None
        self.inputs_rejected = 0
        self._speeds_now = (0.0, 0.0)  # (left, right) belt speeds

    def retune(self, tuning: EstimatorTuning) -> None:
        """A live reload: new noise, gates and variance caps from the next cycle on, state
        and covariance kept. The history buffers keep the length they were built with."""
        self._tune(tuning.filter)

    def _tune(self, tuning: FilterTuning) -> None:
        self.settings = tuning.settings
        self._cap = tuning.cap
        self._qrate = tuning.qrate
        self._q_odo = tuning.q_odo
        self._q_head = tuning.q_head
        self._r_gyro = tuning.r_gyro
        self._gate_gyro = tuning.gate_gyro
        self._gate2 = tuning.gate2
        self._imu_gap_s = tuning.imu_gap_s

    # -- per cycle ------------------------------------------------------------------------
    def step(self, t: float, track: TrackSample, imu: ImuSample | None,
             fix: GnssFix | None) -> Estimate:
        """Predict from this cycle's belt travel; correct with what came; return the estimate.

        An IMU sample's work is spread over three cycles: the one it came in decoded it
        (HIGHRES_IMU, ~45 µs in the demo), the next flushes the covariance (~45 µs), the one
        after makes the gyro update (~40 µs); all three in one cycle made it the loop's
        longest. Its Δ̄ is taken by its time of validity. The update applies to P as of the
        flush, one cycle's prediction still pending: that cycle's process noise is left out
        of S, and the pose rows of the gain miss one cycle's transition. Over a 30 s turning
        replay the pose differs from fusing flush and update together by ≤ 0.15 mm.

        A sample that fails `_usable_*` is dropped and counted: a track sample as if none
        came (no travel, the last speeds)."""
        if _usable_track(track):
            self._predict(track)
            self._speeds_now = (track.left_speed_mps, track.right_speed_mps)
        else:
            self.inputs_rejected += 1
        if imu is not None and not _usable_imu(imu):
            self.inputs_rejected += 1
            imu = None
        if fix is not None and not _usable_fix(fix):
            self.inputs_rejected += 1
            fix = None
        x = self.x
        vl, vr = self._speeds_now
        cr = self._corr
        self._rows.append((t, x[X], x[Y], x[TH], 0.5 * (vr + vl), vr - vl, cr[0], cr[1], cr[2]))
        self._steps += 1
        if fix is not None:
            self._fixes.append(fix)
        fuse, self._imu_fuse = self._imu_fuse, None
        if fuse is not None:
            self._gyro(fuse)
        flush, self._imu_next = self._imu_next, imu
        if flush is not None:
            self._flush(t)
            self._imu_fuse = flush
        if self._fixes:
            self._fuse_or_wait(t, gyro_done=fuse is not None)
        elif fuse is None and flush is None and imu is None:
            self._housekeep(t)
        mean, diff = 0.5 * (vr + vl), vr - vl
        body = BodyVelocity(vx_mps=x[K] * mean + x[B] * diff, vy_mps=x[C] * diff,
                            omega_radps=x[A] * diff)
        pose = Pose(x_m=x[X], y_m=x[Y], theta_rad=x[TH])
        return Estimate(t, pose, body, self.model, self.P[:3, :3], self._model_cov)

    def _fuse_or_wait(self, t: float, gyro_done: bool) -> None:
        """A fix waits for a cycle without a gyro update (the two corrections' costs do not
        add up in one cycle), but one cycle at most: at a loop rate at or below the IMU's
        every cycle has a gyro sample, and its fixes must still be fused."""
        if gyro_done and not self._fix_waited:
            self._fix_waited = True
            return
        self._flush(t)
        if self._gnss(self._fixes.popleft()):
            self._t_gnss = t
        self._slot(t)
        self._fix_waited = False

    def _housekeep(self, t: float) -> None:
        """In a cycle without corrections: a covariance slot every SLOT_EVERY_S, otherwise
        the accumulated prediction into P every flush_every_steps."""
        if t - self._slots[-1][0] >= SLOT_EVERY_S - 1e-9:
            self._flush(t)
            self._slot(t)
        elif self._steps >= self.settings.flush_every_steps:
            self._flush(t)

    def _predict(self, track: TrackSample) -> None:
        sl, sr = track.left_position_m, track.right_position_m
        last = self._track
        self._track = (sl, sr)
        speeds = self._speeds
        if not speeds:
            speeds.append((track.t_s, 0.0, 0))
        elif track.t_s > speeds[-1][0]:  # a repeated (stale) sample adds no row
            _, total, count = speeds[-1]
            speeds.append((track.t_s, total + track.right_speed_mps - track.left_speed_mps,
                           count + 1))
        if last is None:
            return
        dl, dr = sl - last[0], sr - last[1]
        dv = 0.5 * (dr + dl)
        dd = dr - dl
        x = self.x
        k, a, b, c = x[K], x[A], x[B], x[C]
        dth = a * dd
        thm = x[TH] + 0.5 * dth
        cs, sn = math.cos(thm), math.sin(thm)
        bx = k * dv + b * dd
        by = c * dd
        wx = cs * bx - sn * by
        wy = sn * bx + cs * by
        x[X] += wx
        x[Y] += wy
        x[TH] += dth
        acc = self._acc
        b2a = acc[6]
        half = 0.5 * dd
        acc[4] -= wy * (b2a + half)
        acc[5] += wx * (b2a + half)
        acc[6] = b2a + dd
        acc[0] -= wy
        acc[1] += wx
        acc[2] += cs * dv
        acc[3] += sn * dv
        acc[7] += cs * dd
        acc[8] += sn * dd
        acc[9] -= sn * dd
        acc[10] += cs * dd
        acc[11] += abs(dv)
        acc[12] += abs(dd)

    # -- covariance -----------------------------------------------------------------------
    def _flush(self, t: float) -> None:
        """P ← Φ P Φᵀ + Q over the cycles since the last flush."""
        dt = t - self._t_flush
        if self._steps == 0 and dt <= 0.0:
            return
        acc = self._acc
        phi = self._eye.copy()
        phi.flat[_PHI_IDX] = acc[:11]
        P = phi @ self.P @ phi.T
        q = self._qrate * dt
        q[X] = q[Y] = self._q_odo * acc[11]
        q[TH] = self._q_head * acc[12]
        diag = P.reshape(-1)[::N + 1]
        np.minimum(diag + q, np.maximum(diag, self._cap), out=diag)
        self.P = P
        self._T = phi @ self._T
        self._acc = [0.0] * 13
        self._steps = 0
        self._t_flush = t

    def _slot(self, t: float) -> None:
        """Remember (t, P, transition since the previous slot) for late fixes; refresh outputs."""
        self._slots.append((t, self.P, self._T))
        self._T = self._eye
        self._covariances()

    def _covariances(self) -> None:
        """The model's covariance, by first order through (x_ō, y_ō, T̄) = (−c, b, 1)/a."""
        P = self.P
        x = self.x
        a, b, c = x[A], x[B], x[C]
        jac = np.array([[c / (a * a), 0.0, -1.0 / a], [-b / (a * a), 1.0 / a, 0.0],
                        [-1.0 / (a * a), 0.0, 0.0]])
        self._model_cov = jac @ P[A:C + 1, A:C + 1] @ jac.T

    # -- measurements ---------------------------------------------------------------------
    def _gyro(self, imu: ImuSample) -> None:
        """z = (1 + s_g) a Δ̄ + b_g with Δ̄ the mean of the drives' speed differences sampled in the
        IMU's output interval, by their time of validity.

        A sample equal to the last in all three axes is not fused but counted in
        `gyro_repeats`: a frozen IMU repeats its last output (with fresh times), while a live
        one's noise all but never does; fused, a frozen turn rate steers the heading off and
        the fixes are then rejected as a jump. After a gap (MAX_IMU_GAP_INTERVALS) the sample
        only opens the next interval."""
        values = (imu.gyro_z_radps, imu.accel_x_mps2, imu.accel_y_mps2)
        if values == self._imu_last:
            self.gyro_repeats += 1
            return
        self._imu_last = values
        ref = self._imu_ref
        total, count = self._speed_sum_at(imu.t_s)
        self._imu_ref = (imu.t_s, total, count)
        if ref is None or count <= ref[2] or imu.t_s - ref[0] > self._imu_gap_s:
            return
        delta = (total - ref[1]) / (count - ref[2])
        x = self.x
        w = x[A] * delta
        h = ((1.0 + x[SG]) * delta, w)  # ∂z/∂a, ∂z/∂s_g (∂z/∂b_g = 1)
        ph, s = self._gyro_ph(h, self.P)
        r = self._r_gyro + (self.settings.yaw_model_sigma_ratio * w) ** 2
        s += r
        y = imu.gyro_z_radps - ((1.0 + x[SG]) * w + x[BG])
        if not math.isfinite(y):
            self.gyro_rejected += 1
            return
        if y * y > self._gate_gyro * s:
            if self._spinning(ref[0], imu.t_s):
                self._heading_from_gyro(y / (1.0 + x[SG]) * (imu.t_s - ref[0]))
                return
            self._untravelled = [0.0, 0.0]  # not a spin: a new slip, learned below
            ph, s = self._inflate(delta, h, y * y / self._gate_gyro - s, r)
        else:
            if self._disagree_since is not None:
                self._spin_ended()
            self._disagree_since = None
        gain = ph / s
        for i, g in enumerate((gain * y).tolist()):
            x[i] += g
        self.P = self.P - np.outer(gain, ph)
        T = self._T
        self._T = T - np.outer(gain, h[0] * T[A] + h[1] * T[SG] + T[BG])
        self._bound()

    @staticmethod
    def _gyro_ph(h: tuple[float, float], P: np.ndarray) -> tuple[np.ndarray, float]:
        """P Hᵀ and H P Hᵀ for the gyro row H = (∂z/∂a, ∂z/∂s_g, 1) on (a, s_g, b_g)."""
        ph = h[0] * P[:, A] + h[1] * P[:, SG] + P[:, BG]
        return ph, float(h[0] * ph[A] + h[1] * ph[SG] + ph[BG])

    def _spinning(self, t0: float, t: float) -> bool:
        """Gyro and belts disagree since t0 or earlier: within `track_spin_max_s` of the
        start the belts are blamed (a track spinning on a stone or a root), after it the slip
        model. A spin lasts a fraction of a second; a new slip lasts the turn."""
        if self._disagree_since is None:
            self._disagree_since = t0
        return t - self._disagree_since <= self.settings.track_spin_max_s

    def _heading_from_gyro(self, dth: float) -> None:
        """The interval's heading from the gyro instead of the belts (gyrodometry,
        Borenstein & Feng 1996): θ += ((z − b_g)/(1 + s_g) − a Δ̄) δt; the slip parameters
        are kept; and the spinning belt's travel out of the position (_untravel)."""
        self.x[TH] += dth
        self._corr[2] += dth
        self.gyro_spins += 1
        self._untravel(dth)

    def _untravel(self, dth: float) -> None:
        """The belts counted m = −δθ/a more difference than the gyro turned. A belt that
        spins moves faster than the ground in its own direction of travel, so m > 0 is the
        right belt driving forward or the left one driving backward (m < 0 the other way
        round). Where one belt alone can be it (not in a pivot, where both can), its travel
        the ground did not see is to come off the position: Δs̄ = ∓m/2 along the track,
        Δ(v_r − v_l) = −m, through the model as in _predict. It is kept aside until the
        disagreement ends within track_spin_max_s (_spin_ended): one that lasts longer was a
        new slip, whose belt travel the ground did see."""
        x = self.x
        m = -dth / x[A]
        vl, vr = self._speeds_now
        right = vr != 0.0 and (m > 0.0) == (vr > 0.0)
        left = vl != 0.0 and (m > 0.0) == (vl < 0.0)
        if right == left:
            return
        mean = -0.5 * m if right else 0.5 * m
        bx = x[K] * mean - x[B] * m
        by = -x[C] * m
        cs, sn = math.cos(x[TH]), math.sin(x[TH])
        pending = self._untravelled
        pending[0] += cs * bx - sn * by
        pending[1] += sn * bx + cs * by

    def _spin_ended(self) -> None:
        """Gyro and belts agree again within the window: it was a spin; its travel goes."""
        wx, wy = self._untravelled
        x = self.x
        x[X] += wx
        x[Y] += wy
        self._corr[0] += wx
        self._corr[1] += wy
        self._untravelled = [0.0, 0.0]

    def _speed_sum_at(self, t: float) -> tuple[float, int]:
        """Running sum of v_r − v_l, and the count of samples, up to time t."""
        speeds = self._speeds
        if not speeds:  # no usable track sample yet
            return 0.0, 0
        i = len(speeds) - 1
        while i > 0 and speeds[i][0] > t:
            i -= 1
        return speeds[i][1], speeds[i][2]

    def _inflate(self, delta: float, h: tuple[float, float], extra: float, r: float
                 ) -> tuple[np.ndarray, float]:
        """A gyro innovation beyond the gate: the slip changed (a turn began, the soil
        changed), not the gyro. Grow the variance of what explains it, a while turning and
        the bias when not, until the innovation is at the gate; never lock the gyro out."""
        P = self.P.copy()
        if abs(delta) >= INFLATE_MIN_DELTA_MPS:
            P[A, A] += extra / (h[0] * h[0])
        else:
            P[BG, BG] += extra
        self.P = P
        self.gyro_inflations += 1
        ph, s = self._gyro_ph(h, P)
        return ph, s + r

    def _gnss(self, fix: GnssFix) -> bool:
        """Larsen's delayed update: innovation at the fix's time, gain through M P_s.
        True when the state was corrected."""
        t_v = fix.t_s
        slots = self._slots
        # The covariance of the fix's time, but never from before the last GNSS update: M
        # holds the gyro updates since, not a GNSS one (fixes overlap when the latency is
        # not below the period); the prediction still comes from the row at t_v itself.
        t_s = max(t_v, self._t_gnss)
        j = len(slots) - 1
        while j >= 0 and slots[j][0] > t_s + 1e-9:
            j -= 1
        row = self._row_at(t_v)
        if j < 0 or row is None:
            self.gnss_stale += 1
            return False
        M = self._T
        for i in range(len(slots) - 1, j, -1):
            M = M @ slots[i][2]
        P_s = slots[j][1]
        H, y = self._gnss_model(fix, row)
        resets = self.gnss_resets
        HP = H @ P_s
        S = HP @ H.T
        sigma, onset = self._within_spell(fix, y)
        sp, sv = sigma ** 2, fix.sigma_vel_mps ** 2
        S.reshape(-1)[::5] += (sp, sp, sv, sv)
        keep = self._gate(S, y, sigma)
        if onset and keep is not None:  # its position went into the offset, not the state
            keep = slice(2, 4) if keep.stop == 4 else None
        if keep is None:
            return self.gnss_resets > resets
        y, S = y[keep], S[keep, keep]
        cross = M @ HP[keep].T
        gain = cross @ np.linalg.inv(S)
        dx = (gain @ y).tolist()
        x = self.x
        for i, d in enumerate(dx):
            x[i] += d
        cr = self._corr
        cr[0] += dx[X]
        cr[1] += dx[Y]
        cr[2] += dx[TH]
        P = self.P - gain @ cross.T
        self.P = 0.5 * (P + P.T)
        self._bound()
        return True

    def _within_spell(self, fix: GnssFix, y: np.ndarray) -> tuple[float, bool]:
        """The fix's position σ, and whether it opens a spell of a solution ranked below the
        best seen. In such a spell y's position is made relative, in place: less the offset
        of the spell's first fix (the module docstring), its σ × `float_sigma_scale`."""
        rank = _FIX_RANK.get(fix.fix_type, 0)
        if rank >= self._best_rank:
            self._best_rank = rank
            self._spell_type = None
            return fix.sigma_m, False
        self.gnss_downgraded += 1
        onset = self._spell_type != fix.fix_type
        if onset:
            self._spell_type = fix.fix_type
            self._spell_offset = (float(y[0]), float(y[1]))
        y[0] -= self._spell_offset[0]
        y[1] -= self._spell_offset[1]
        return fix.sigma_m * self.settings.float_sigma_scale, onset

    def _row_at(self, t_v: float) -> tuple[float, ...] | None:
        """The last history row at or before t_v (rows are one loop period apart)."""
        rows = self._rows
        if not rows or rows[0][0] > t_v + 1e-9 or t_v > rows[-1][0] + self.period_s:
            return None  # before the history, or after now (int() below overflowed on it)
        i = len(rows) - 1 - int((rows[-1][0] - t_v) / self.period_s)
        i = min(max(i, 0), len(rows) - 1)
        while i > 0 and rows[i][0] > t_v + 1e-9:
            i -= 1
        while i + 1 < len(rows) and rows[i + 1][0] <= t_v + 1e-9:
            i += 1
        return rows[i]

    def _gnss_model(self, fix: GnssFix, row: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Position and ground velocity predicted for the fix's time, and their Jacobian."""
        _, px, py, th, mean, diff, c0, c1, c2 = row
        cr, x = self._corr, self.x
        px += cr[0] - c0
        py += cr[1] - c1
        th += cr[2] - c2
        cs, sn = math.cos(th), math.sin(th)
        bx = x[K] * mean + x[B] * diff
        by = x[C] * diff
        vx, vy = cs * bx - sn * by, sn * bx + cs * by
        H = np.zeros((4, N))
        H[0, X] = H[1, Y] = 1.0
        H[2, TH], H[3, TH] = -vy, vx
        H[2, K], H[3, K] = cs * mean, sn * mean
        H[2, B], H[3, B] = cs * diff, sn * diff
        H[2, C], H[3, C] = -sn * diff, cs * diff
        y = np.array([fix.east_m - px, fix.north_m - py, fix.vel_east_mps - vx,
                      fix.vel_north_mps - vy])
        return H, y

    def _gate(self, S: np.ndarray, y: np.ndarray, sigma_m: float) -> slice | None:
        """χ² gates on the position and the velocity innovation; the rows kept, if any."""
        position = _nis2(S[:2, :2], y[:2]) <= self._gate2
        velocity = _nis2(S[2:, 2:], y[2:]) <= self._gate2
        if position:
            self._consecutive = 0
            self.gnss_accepted += 1
        else:
            self.gnss_rejected += 1
            self.gnss_rejected_offset_m = math.hypot(float(y[0]), float(y[1]))
            self._consecutive += 1
            if self._consecutive >= self.settings.max_consecutive_rejections:
                self._reanchor(sigma_m, y)
                return None
        if not velocity:
            self.gnss_velocity_rejected += 1
        if position:
            return slice(0, 4) if velocity else slice(0, 2)
        return slice(2, 4) if velocity else None

    def _reanchor(self, sigma_m: float, y: np.ndarray) -> None:
        """The GNSS solution moved for good: take its position, forget the old one's certainty."""
        x = self.x
        x[X] += float(y[0])
        x[Y] += float(y[1])
        self._corr[0] += float(y[0])
        self._corr[1] += float(y[1])
        P = self.P.copy()
        P[:2, :] = 0.0
        P[:, :2] = 0.0
        P[X, X] = P[Y, Y] = sigma_m ** 2
        self.P = P
        self._consecutive = 0
        self.gnss_resets += 1

    def _bound(self) -> None:
        """Keep the parameters physical (T/2 ≤ T̄ ≤ 4T, speed ratio positive); new model."""
        x = self.x
        lo, hi = self.a_bounds
        x[A] = min(max(x[A], lo), hi)
        x[K] = min(max(x[K], 0.5), 1.5)
        x[SG] = min(max(x[SG], -MAX_GYRO_SCALE_ERROR), MAX_GYRO_SCALE_ERROR)
        self.model = self._model()

    def _model(self) -> VirtualModel:
        x = self.x
        a = x[A]
        return self.limits.apply(VirtualModel(-x[C] / a, x[B] / a, 1.0 / a))


def _nis2(S: np.ndarray, y: np.ndarray) -> float:
    """yᵀ S⁻¹ y for a 2-vector, closed form."""
    a, b, c, d = S[0, 0], S[0, 1], S[1, 0], S[1, 1]
    det = a * d - b * c
    if not det > 0.0:
        return math.inf
    return float((d * y[0] * y[0] - (b + c) * y[0] * y[1] + a * y[1] * y[1]) / det)


def _within(bound: float, *values: float) -> bool:
    """All values in [−bound, bound]; False for NaN."""
    return all(-bound <= v <= bound for v in values)


def _usable_track(s: TrackSample) -> bool:
    """_within's bounds written out (False for NaN): this runs every cycle, and all() over a
    generator cost several times the comparisons."""
    v, p = MAX_INPUT_SPEED_MPS, MAX_INPUT_DISTANCE_M
    return math.isfinite(s.t_s) and -v <= s.left_speed_mps <= v \
        and -v <= s.right_speed_mps <= v and -p <= s.left_position_m <= p \
        and -p <= s.right_position_m <= p


def _usable_imu(s: ImuSample) -> bool:
    """As _usable_track, _within written out."""
    w, a = MAX_INPUT_RATE_RADPS, MAX_INPUT_ACCEL_MPS2
    return math.isfinite(s.t_s) and -w <= s.gyro_z_radps <= w \
        and -a <= s.accel_x_mps2 <= a and -a <= s.accel_y_mps2 <= a


def _usable_fix(fix: GnssFix) -> bool:
    """Every field the filter reads in range (the fix type ranks a spell: garbage there is a
    garbage fix); `satellites` is the ground station's only."""
    return math.isfinite(fix.t_s) and math.isfinite(fix.fix_type) \
        and _within(MAX_INPUT_DISTANCE_M, fix.east_m, fix.north_m) \
        and _within(MAX_INPUT_SPEED_MPS, fix.vel_east_mps, fix.vel_north_mps) \
        and 0.0 < fix.sigma_m <= MAX_INPUT_DISTANCE_M \
        and 0.0 < fix.sigma_vel_mps <= MAX_INPUT_SPEED_MPS
