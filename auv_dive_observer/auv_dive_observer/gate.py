"""The gates of the observer node (pure python): which y = [z, theta] it uses (MeasurementGate),
and which sample a (re)started observer may trust (RestartGate)."""
from __future__ import annotations

import math

from auv_dive_msgs_py.scenario.errors import BadInput, as_integer, as_number
from auv_dive_msgs_py.scenario.envelope import Z_RANGE

__all__ = ['MeasurementGate', 'RestartGate']


class MeasurementGate:
    """Which measurements y = [z, theta] the observer node lets through (pure python).

    ``check(y, y_pred)`` -> (accept, reason, reinit):

    * non-finite entry -> reject, 'nonfinite_y';
    * depth outside [depth_min, depth_max] m or |pitch| > pitch_max rad ->
      reject, 'out_of_range_y' (a reading no vehicle state explains; the default range is
      the physical envelope's, ``auv_dive_msgs_py.scenario.envelope.Z_RANGE``);
    * the same reading, bit for bit, ``stale_samples`` times in a row ->
      reject, 'stale_y' (a frozen sensor; a moving vehicle's noise-free or
      noisy reading never repeats exactly) until the value changes;
    * |y - y_pred| above (gate_depth, gate_pitch) -> reject, 'spike_y', where
      y_pred is the observer's one-step prediction (None: no prediction yet,
      e.g. right after a start); after ``reacquire_samples`` such rejections in
      a row the reading is accepted with reinit = True (the prediction, not the
      sensor, is what went wrong: the observer starts again from y, E15).
    """

    def __init__(self, depth_min=Z_RANGE[0], depth_max=Z_RANGE[1], pitch_max=math.pi / 2,
                 gate_depth=0.5, gate_pitch=math.radians(10.0), stale_samples=10,
                 reacquire_samples=50):
        depth_min, depth_max = as_number('depth_min', depth_min), as_number('depth_max', depth_max)
        if not depth_min < depth_max:
            raise BadInput(f'depth range: min {depth_min!r} must be < max {depth_max!r}')
        self.depth_min, self.depth_max = depth_min, depth_max
        self.pitch_max = as_number('pitch_max', pitch_max, positive=True)
        self.gate = (as_number('gate_depth', gate_depth, positive=True),
                     as_number('gate_pitch', gate_pitch, positive=True))
        self.stale_samples = as_integer('stale_samples', stale_samples, lo=1)
        self.reacquire_samples = as_integer('reacquire_samples', reacquire_samples, lo=1)
        self.reset()

    def reset(self):
        self._last_raw = None
        self._repeats = 0
        self._spikes = 0

    @property
    def repeats(self) -> int:
        """How many times in a row the last checked reading has come, bit for bit (1: a new one)."""
        return self._repeats

    def check(self, y, y_pred=None):
        z, th = float(y[0]), float(y[1])
        if not (math.isfinite(z) and math.isfinite(th)):
            return False, 'nonfinite_y', False
        if not (self.depth_min <= z <= self.depth_max) or abs(th) > self.pitch_max:
            return False, 'out_of_range_y', False
        raw = (z, th)
        self._repeats = self._repeats + 1 if raw == self._last_raw else 1
        self._last_raw = raw
        if self._repeats >= self.stale_samples:
            return False, 'stale_y', False
        if y_pred is not None and all(math.isfinite(float(v)) for v in y_pred):
            if abs(z - float(y_pred[0])) > self.gate[0] or abs(th - float(y_pred[1])) > self.gate[1]:
                self._spikes += 1
                if self._spikes < self.reacquire_samples:
                    return False, 'spike_y', False
                self._spikes = 0
                return True, 'reacquired', True
        self._spikes = 0
        return True, None, False


class RestartGate:
    """Which sample a (re)started observer may trust (issue 12, item 8; E15).

    An observer with no state initialises from one measurement (E15: w = q = 0)
    and from then on gates every measurement against its own one-step
    prediction.  If that first sample was an outlier (a spike while the node
    restarted), every good sample after it looks like the outlier to the gate,
    and the observer rejected them for ``reacquire_s`` (49 good measurements,
    estimate 9.9 m against a true -0.05 m).

    Rule: for ``window`` samples after an initialisation, two consecutive
    rejected samples that agree with each other (within the measurement gate:
    |dz| <= gate_depth, |dtheta| <= gate_pitch) outvote the single sample the
    observer started from: the observer initialises again from the second of
    them, i.e. from a gated, consistent pair, and the window starts again.  A
    real vehicle moves millimetres per sample, a spike jumps by the gate or more,
    so a good pair never disagrees and an outlier is never confirmed by its
    successor unless it lasts two samples or more (then the estimate follows it
    for that long and comes back two samples after it ends).  Pure Python.
    """

    def __init__(self, gate, window: int = 50):
        self.gate = (float(gate[0]), float(gate[1]))
        self.window = int(window)
        self.left = 0          # samples of the window still to go (0 = inactive)
        self.last_rejected = None

    def initialised(self, y) -> None:
        """The observer (re)started from measurement y."""
        self.left = self.window
        self.last_rejected = None

    def _agree(self, a, b) -> bool:
        return abs(a[0] - b[0]) <= self.gate[0] and abs(a[1] - b[1]) <= self.gate[1]

    def wrong_init(self, y, accepted: bool, reason=None) -> bool:
        """True: start again from y (it and the rejected sample before it agree, the start sample did not)."""
        if self.left <= 0:
            return False
        self.left -= 1
        y = (float(y[0]), float(y[1]))
        if accepted or reason not in (None, 'spike_y') or not all(map(math.isfinite, y)):
            self.last_rejected = None
            return False
        prev, self.last_rejected = self.last_rejected, y
        if prev is not None and self._agree(prev, y):
            self.initialised(y)
            return True
        return False
