"""The measurement gate of the observer node (pure python): which y = [z, theta] it uses."""
from __future__ import annotations

import math

from auv_dive_msgs_py.errors import BadInput, as_integer, as_number

__all__ = ['MeasurementGate']


class MeasurementGate:
    """Which measurements y = [z, theta] the observer node lets through (pure python).

    ``check(y, y_pred)`` -> (accept, reason, reinit):

    * non-finite entry -> reject, 'nonfinite_y';
    * depth outside [depth_min, depth_max] m or |pitch| > pitch_max rad ->
      reject, 'out_of_range_y' (a reading no vehicle state explains);
    * the same reading, bit for bit, ``stale_samples`` times in a row ->
      reject, 'stale_y' (a frozen sensor; a moving vehicle's noise-free or
      noisy reading never repeats exactly) until the value changes;
    * |y - y_pred| above (gate_depth, gate_pitch) -> reject, 'spike_y', where
      y_pred is the observer's one-step prediction (None: no prediction yet,
      e.g. right after a start); after ``reacquire_samples`` such rejections in
      a row the reading is accepted with reinit = True (the prediction, not the
      sensor, is what went wrong: the observer starts again from y, E15).
    """

    def __init__(self, depth_min=-10.0, depth_max=1000.0, pitch_max=math.pi / 2,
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
