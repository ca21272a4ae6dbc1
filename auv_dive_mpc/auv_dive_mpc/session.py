"""The MPC node's protocol, without rclpy: one command per estimate, and what happens on
retransmissions, stale estimates, gaps, controller failures and restarts.

``MpcSession`` is fed the converted inputs of the node (estimates, references,
the sim's diagnostics) and returns what to publish, in order: :class:`Command`
(/auv/elevator_cmd) and :class:`~auv_dive_msgs_py.interface.contract.Diagnostic`
(/auv/mpc/diagnostics, the controller figures of the step plus z_ref, theta_ref
and the faults).

An estimate whose stamp was already answered (a lockstep retransmission) gets
the same command again without a new solve: the controller is stateful (u(k-1),
warm start), so solving twice would change it.

Run-time faults (WARN, message naming what happened; a command is published for
every estimate):

* non-finite estimate: the command is held (the core's 'nonfinite-state'
  fallback: delta(k) = delta(k-1), within the limits);
* a finite estimate outside the physical envelope (``auv_dive_msgs_py.scenario.envelope``:
  |z|, |w|, |q|, |theta| beyond their bounds; e.g. 1e300 from a hostile
  publisher): never computed with.  The first one for a stamp is ignored (no
  command: the observer's own estimate for that stamp is answered when it
  comes), a second one for the same stamp (the observer's own, retransmitted)
  holds the command; counted ('rejected_estimates' in the status values) and
  said ('estimate_rejected') with the next command (issue 25 item 3);
* stale estimate: an estimate the observer marks as a prediction (the
  unobserved variance on its covariance diagonal) for ``max_coast_ns`` of
  sample time or longer in a row: the command is held (``ctrl.hold()``, no
  solve) until a corrected estimate arrives;
* a gap in the estimate stamps (dropped measurements, a dead observer): the
  sim held the last command meanwhile; reported, then controlled as usual;
* a QP that did not converge or whose result violates the constraints: the
  core's fallback (clip to the input and rate box), reported with its status;
* any other exception in the controller step: ERROR status, command held;
* a message of a foreign publisher (``on_foreign``: the node tells by its GID,
  ``runtime.owninputs``): never answered, counted ('foreign_messages') and said
  ('foreign_message') with the next command (issue 25);
* a rejected setpoint (non-finite, outside this controller's bounds or the
  documented ranges, ``auv_dive_msgs_py.scenario.ranges``) or a malformed input
  message: ignored (the previous setpoint stays) and said as a WARN
  ('reference_rejected', 'malformed_message') with the next command;
* started (or restarted after a kill) at t > 0: u(k-1) is the command the sim
  says it holds (its last 'held' value on /auv/sim/diagnostics,
  ``ctrl.reset(u_prev=...)``), else 0 (E14), and said so.  In a lockstep graph
  that expects subscribers, a restarted node first lets the sim retransmit
  (its retry status carries 'held') for up to ``join_wait_s`` wall seconds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Optional, Union

import numpy as np

from auv_dive_msgs_py.interface.contract import (DIAG_ERROR, DIAG_OK, DIAG_WARN, UNOBSERVED_VARIANCE,
                                       Diagnostic, controller_diag_values, seconds_from_ns)
from auv_dive_msgs_py.interface.provenance import PENDING_MAX_WAIT_S
from auv_dive_msgs_py.scenario.errors import BadInput
from auv_dive_msgs_py.scenario.ranges import check_reference
from auv_dive_msgs_py.scenario.envelope import state_problem

__all__ = ['MpcSession', 'Command', 'Diagnostic', 'is_uncorrected']

ANSWERED_KEEP = 16
#: MpcSession._envelope: ignore this estimate (no command).
_SKIP = object()


@dataclass(frozen=True)
class Command:
    """delta(t_ns), rad: the elevator command answering the estimate stamped t_ns."""
    t_ns: int
    delta: float


Output = Union[Command, Diagnostic]


def is_uncorrected(z_variance: float) -> bool:
    """True if an estimate's [z, z] covariance entry marks it as a prediction (observer coast)."""
    return z_variance >= 0.5 * UNOBSERVED_VARIANCE


#: Wall seconds a restarted node waits for the sim's 'held' command (module doc).  Longer than
#: the time ``provenance.Pending`` may hold the sim's status while the graph does not yet list
#: its publisher: with 2 s, a restart under load started from 0 instead of the held command
#: (tests/test_faults.py, 1 run in 3 here).
JOIN_WAIT_S = PENDING_MAX_WAIT_S + 1.0


class MpcSession:
    """Protocol of the MPC node around a controller (``make_controller``)."""

    def __init__(self, ctrl, ref, Ts_ns: int, *, max_coast_ns: int = 250_000_000,
                 join_wait: bool = False, t_start: float = 0.0, join_wait_s: float = JOIN_WAIT_S,
                 reference_at=None, load_names=None, state_bias=None):
        self.ctrl = ctrl
        self.ref = np.asarray(ref, float)
        # reference_at(k, z_target) -> the depth the controller sees at sample k (a
        # ramped setpoint, Scenario.depth_reference at k Ts, as the in-process runner
        # computes it); None: the setpoint itself
        self.reference_at = reference_at
        # Load states d^ (issues 14, 17) and F^: with ``load_names`` (a tuple, empty when the
        # observer sends F^ only: contract.disturbance_layout) the observer sends them on their
        # own topic and an estimate waits for those of its stamp (two topics arrive in any
        # order); ``state_bias`` (truth + offset-free) estimates the bias from the state here.
        self.load_names = load_names
        # the node clears this while no one publishes load states (an MPC fed by another
        # estimator, or started alone): the estimate is then answered without d^
        self.load_expected = load_names is not None
        self.state_bias = state_bias
        self.dist = {}            # t_ns -> (d^, the observer's F^ or None)
        self.waiting = {}         # t_ns -> (xhat, uncorrected, now) waiting for its d^
        self.Ts_ns = int(Ts_ns)
        self.max_coast_ns = int(max_coast_ns)
        # lockstep graph with expected subscribers: a restarted node waits for the sim's 'held'
        self.join_wait = bool(join_wait)
        self.join_wait_s = float(join_wait_s)
        self.join_until = float(t_start) + self.join_wait_s
        self.answered = {}        # t_ns -> delta of the last few samples
        self.count = 0
        self.last_t = None        # stamp of the last estimate answered
        self.coast_since = None   # stamp of the first of a run of uncorrected estimates
        self.sim_held = None      # the command the sim last said it holds (rad)
        self.pending_faults = []  # (fault, note) of rejected inputs, said with the next command
        self.malformed = 0        # malformed input messages ignored
        self.rejected = 0         # estimates outside the envelope (issue 25 item 3)
        self.rejected_stamps = set()   # stamps whose estimate was ignored once
        self.foreign = 0          # messages of foreign publishers ignored (issue 25; the node tells them)

    # --- inputs ---------------------------------------------------------------
    def restart_join_wait(self, now: float) -> None:
        """The join wait counts from ``now`` (wall s): when the node starts answering, not when
        it was built (waiting for its writers to match may take seconds under load)."""
        self.join_until = float(now) + self.join_wait_s

    def on_sim_status(self, values: dict) -> None:
        held = values.get('held')
        if isinstance(held, (int, float)) and math.isfinite(held):
            self.sim_held = float(held)

    def set_reference(self, r) -> Optional[str]:
        """Take a new setpoint [z_ref, theta_ref]; returns why it was ignored, or None."""
        r = np.asarray(r, float)
        if not np.all(np.isfinite(r)):
            why = f'ignored non-finite reference {r.tolist()}'
        else:
            try:
                r = self.ctrl.check_reference(r)   # the bounds of this controller's tuning
                check_reference(float(r[0]), float(r[1]))   # the documented ranges (issue 12 item 10)
            except BadInput as e:
                why = f'ignored reference: {e}'
            else:
                self.ref = r
                return None
        self.pending_faults.append(('reference_rejected', f'{why}: keeping {self.ref.tolist()}'))
        return why

    def on_malformed(self, topic: str, reason: str) -> None:
        """An input message that could not be converted (e.g. a foreign publisher's): counted, said."""
        self.malformed += 1
        self.pending_faults.append(('malformed_message', f'malformed {topic} ignored ({self.malformed} so far): '
                                                         f'{reason}'))

    def on_foreign(self, topic: str) -> None:
        """A message of a foreign publisher on ``topic`` (the node tells by its GID): never
        answered, never the controller's; counted ('foreign_messages' in the status values from
        now on) and said with the next command, on the first and every 100th."""
        self.foreign += 1
        if self.foreign % 100 == 1:
            self.pending_faults.append(('foreign_message', f'{topic} from a foreign publisher (not the run\'s '
                                                           f'own node) ignored ({self.foreign} so far)'))

    def on_disturbance(self, t_ns: int, d, fin=None) -> List[Output]:
        """The observer's load states d^(t_ns) (None: it sends F^ only) and its F^, ``fin``
        (None: not sent, a bag from before F^ travelled: the controller predicts with 1);
        answers the estimate that waited for them."""
        self.dist[t_ns] = (None if d is None else np.asarray(d, float), fin)
        if len(self.dist) > 64:
            for t in sorted(self.dist)[:-32]:
                del self.dist[t]
        waiting = self.waiting.pop(t_ns, None)
        return [] if waiting is None else self.on_estimate(t_ns, *waiting)

    def on_estimate(self, t_ns: int, xhat, uncorrected: bool, now: float = 0.0) -> List[Output]:
        """Answer x^(t_ns) with u(t_ns) (``now``: wall seconds, for the join wait only)."""
        if t_ns in self.answered:
            return [Command(t_ns, self.answered[t_ns])]
        hold_why = self._envelope(t_ns, xhat)
        if hold_why is _SKIP:
            return []
        if self.load_names is not None and self.load_expected and t_ns not in self.dist:
            self.waiting[t_ns] = (xhat, uncorrected, now)
            if len(self.waiting) > ANSWERED_KEEP:
                del self.waiting[min(self.waiting)]
            return []
        if (self.last_t is None and t_ns > 0 and self.sim_held is None and self.join_wait
                and now < self.join_until):
            # Joined a running lockstep graph without knowing the command the plant
            # holds: let the sim retransmit (its retry status carries 'held') first.
            return []
        notes, faults = [], []
        self._note_start_or_gap(t_ns, faults, notes)
        if uncorrected:
            self.coast_since = t_ns if self.coast_since is None else self.coast_since
        else:
            self.coast_since = None
        level = DIAG_OK
        if hold_why is not None:
            res = self.ctrl.hold()
            faults.append('estimate_rejected')
            notes.append(f'{hold_why}: holding {res.delta:.6g} rad')
        elif uncorrected and t_ns - self.coast_since >= self.max_coast_ns:
            res = self.ctrl.hold()
            faults.append('stale_estimate')
            notes.append(f'estimate not corrected by a measurement for '
                         f'{seconds_from_ns(t_ns - self.coast_since):.3f} s (> max_coast_s): holding {res.delta:.6g} rad')
        else:
            res, level = self._solve(t_ns, np.asarray(xhat, float), faults, notes)
        u = float(res.delta)
        values, status = controller_diag_values(res), str(res.status)
        self.answered[t_ns] = u
        if len(self.answered) > ANSWERED_KEEP:
            del self.answered[min(self.answered)]
        self.last_t = t_ns
        self.count += 1
        values['z_ref'] = float(self.ref[0])
        values['theta_ref'] = float(self.ref[1])
        if self.rejected:
            values['rejected_estimates'] = self.rejected
        if self.foreign:
            values['foreign_messages'] = self.foreign
        for f, note in self.pending_faults:
            faults.append(f)
            notes.append(note)
        self.pending_faults.clear()
        if faults:
            values['fault'] = ','.join(faults)
            level = max(level, DIAG_WARN)
            status = '; '.join(notes) if notes else status
        return [Command(t_ns, u), Diagnostic(t_ns, level, status, values)]

    def _envelope(self, t_ns: int, xhat):
        """None for an estimate in the envelope (or non-finite: the core holds), _SKIP to ignore
        it, else the note of a hold (a second rejected estimate for the same stamp)."""
        x = np.asarray(xhat, float)
        if x.shape != (4,) or not np.all(np.isfinite(x)):
            return None
        why = state_problem(x)
        if why is None:
            return None
        self.rejected += 1
        why = f'estimate stamped t = {seconds_from_ns(t_ns):.3f} s rejected: {why} ({self.rejected} so far)'
        if t_ns in self.rejected_stamps:
            return why
        self.rejected_stamps.add(t_ns)
        if len(self.rejected_stamps) > ANSWERED_KEEP:
            self.rejected_stamps.discard(min(self.rejected_stamps))
        self.pending_faults.append(('estimate_rejected', f'{why}: ignored'))
        return _SKIP

    # --- steps ----------------------------------------------------------------
    def _note_start_or_gap(self, t_ns: int, faults: list, notes: list) -> None:
        if self.last_t is None and t_ns > 0:
            faults.append('restart')
            if self.sim_held is not None:
                self.ctrl.reset(u_prev=self.sim_held)
                notes.append(f'started at t = {seconds_from_ns(t_ns):.3f} s: u(k-1) = {self.ctrl.u_prev:.6g} rad, '
                             "the command the sim holds")
            else:
                notes.append(f'started at t = {seconds_from_ns(t_ns):.3f} s: u(k-1) unknown, taken as 0 (E14)')
        elif self.last_t is not None and t_ns - self.last_t > self.Ts_ns:
            n = (t_ns - self.last_t) // self.Ts_ns - 1
            faults.append(f'estimate_gap_{n}')
            notes.append(f'{n} sample(s) without an estimate before this one (the sim held the command)')
            self.ctrl.forget_history()     # x^(k-1) is not the previous sample's (eq. 46)

    def _reference(self, t_ns: int) -> np.ndarray:
        if self.reference_at is None:
            return self.ref
        return np.array([self.reference_at(t_ns // self.Ts_ns, self.ref[0]), self.ref[1]])

    def _solve(self, t_ns: int, xhat: np.ndarray, faults: list, notes: list):
        """(StepResult, level) of one controller step; a failing step holds the command."""
        try:
            d, fin = self.dist.pop(t_ns, (None, None)) if self.load_names is not None else (None, None)
            if self.state_bias is not None:   # with the F^ the last step predicted with (runner order)
                d = self.state_bias.update(xhat, self.ctrl.u_prev, self.ctrl.fin_gain)
            if fin is not None:            # the estimation side's F^ (contract.FIN_GAIN): one per loop
                self.ctrl.set_fin_gain(fin)
            self.ctrl.set_disturbance(d)
            res = self.ctrl.step(xhat, self._reference(t_ns))
            u = float(res.delta)
            if res.fallback == 'nonfinite-state':
                faults.append('nonfinite_estimate')
                notes.append(f'non-finite estimate {xhat.tolist()}: holding {u:.6g} rad')
            elif res.fallback:
                faults.append(res.fallback)
                notes.append(f'QP {res.status}: fallback {res.fallback}, command {u:.6g} rad')
            if not math.isfinite(u):   # never sent: hold instead
                raise ValueError(f'controller returned {u!r}')
            return res, DIAG_OK
        except Exception as e:  # noqa: BLE001 - a node must keep answering
            res = self.ctrl.hold()
            faults.append('controller_error')
            notes.append(f'controller step failed ({type(e).__name__}: {e}): holding {res.delta:.6g} rad')
            return res, DIAG_ERROR
