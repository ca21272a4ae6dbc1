"""The observer node's protocol, without rclpy: which y(k) is answered when, with which
u(k-1), and what happens on gaps, rejected measurements and restarts.

``ObserverSession`` is fed the converted inputs of the node (measurements,
commands, the sim's diagnostics, a wall-clock tick) and returns what to publish,
in order: :class:`Estimate` (/auv/state_estimate) and
:class:`~auv_dive_msgs_py.interface.contract.Diagnostic` (/auv/observer/diagnostics).

Reacting in callbacks (SPEC s4): an estimate is computed when both y(k) and
u(k-1) are there.  Messages of different publishers arrive in any order, so
measurements wait in a buffer until the command answering the previous
sample has arrived:

* lockstep: y(k) waits for u(k-1) (the command stamped t_{k-1}) if this node
  answered t_{k-1} (so a command for it is due).  If it does not come within
  ``u_wait_s`` wall seconds (the sim gave up waiting for the MPC and held its
  last command), the last command received is used and the fault
  ``u_prev_missing`` is reported.  The first measurement (or one after a
  gap) uses the last command received, 0 before any (E14).  The sim's
  ``cmd_timeout`` status names the command it held for a sample: that is
  u(k-1) for the next one (no waiting for an answer that will not come).
* realtime: no waiting; u(k-1) is the latest command received (what the
  sim's zero-order hold applies).

A measurement whose stamp was already answered (a lockstep retransmission)
is answered again with the same estimate, without updating the observer.

Run-time faults (each reported as a WARN status naming what happened; the
estimate is still published for the sample):

* a measurement the gate rejects (:class:`~auv_dive_observer.gate.MeasurementGate`:
  NaN/inf, out of range, frozen for ``stale_samples`` samples, or further than
  the gate from the one-step prediction) is not used: the observer predicts
  through it (the core's open-loop step with u(k-1)); when the gate calls a reading
  frozen, the exact repeats of it used before that are undone ('stale_rollback':
  the observer as it was before them predicts through them);
* a gap in the stamps (dropped samples) is predicted through sample by
  sample with the held command; a gap over ``max_gap`` samples re-initialises;
* started (or restarted after a kill) at t > 0: the observer has no state and
  initialises from the first measurement it gets (E15: w = q = 0), said so
  in the status of that sample.  For ``reacquire_samples`` after any
  initialisation a :class:`~auv_dive_observer.gate.RestartGate` lets two
  consecutive rejected samples that agree with each other outvote the start
  sample ('reinit_consistent_pair'): started on a spike, it re-initialises from
  a gated, consistent pair instead of rejecting every good sample after it;
* u(k-1) is the command the actuator applies
  (:class:`~auv_dive_msgs_py.vehicle.actuator.ActuatorGuard`, the plant's rate and
  angle limits): a command it cannot follow is limited ('cmd_limited'), a
  non-finite one holds the previous angle ('nonfinite_cmd');
* a message of a foreign publisher (``on_foreign``: the node tells by its GID,
  ``runtime.owninputs``): never used, counted ('foreign_messages') and said
  ('foreign_message') with the next estimate (issue 25);
* a malformed input message (e.g. a JointState without the 'elevator' joint,
  from a foreign publisher) is ignored and counted ('malformed_cmd', said
  with the next estimate).

An estimate not corrected by a measurement (a prediction) carries the
unobserved variance (``contract.UNOBSERVED_VARIANCE``) on the diagonal of its
covariance; a corrected one carries none (None: all zero).  The MPC counts
such samples and holds its command after ``max_coast_s``.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import List, Optional, Union

import numpy as np

from auv_dive_msgs_py.vehicle.actuator import ActuatorGuard
from auv_dive_msgs_py.interface.contract import (DIAG_OK, DIAG_WARN, UNOBSERVED_VARIANCE, Diagnostic,
                                       seconds_from_ns)

from .estimators import sends_fin_gain
from .gate import MeasurementGate, RestartGate

__all__ = ['ObserverSession', 'Estimate', 'Diagnostic', 'COAST_COV']

NAN2 = np.array([np.nan, np.nan])
#: Covariance of an estimate that no measurement corrected (a prediction).
COAST_COV = np.eye(4) * UNOBSERVED_VARIANCE
#: How many answered samples are kept for retransmissions, and commands buffered.
ANSWERED_KEEP = 16
CMDS_MAX, CMDS_KEEP = 64, 32


@dataclass(frozen=True)
class Estimate:
    """x^(t_ns) = [w, q, z, theta] to publish; ``cov`` None (corrected) or COAST_COV;
    ``d`` the load states d^(t_ns) of an observer with a load model (else None);
    ``fin`` the fin-effectiveness estimate F^ (contract.FIN_GAIN, with d if any), or None."""
    t_ns: int
    xhat: np.ndarray
    cov: Optional[np.ndarray] = None
    d: Optional[np.ndarray] = None
    fin: Optional[float] = None


Output = Union[Estimate, Diagnostic]


class ObserverSession:
    """Lockstep/realtime protocol of the observer node around an observer core.

    ``obs`` is a ``make_observer`` observer, or None for ``observer:=truth``
    (the ground truth is republished as the estimate, :meth:`on_truth`).
    ``truth_fin`` (truth with the fin estimate on: ``estimators.TruthFin``) computes F^
    from x(k) and u(k-1); the truth then waits for u(k-1) as a measurement does.
    """

    def __init__(self, obs, model, Ts_ns: int, *, mode: str = 'lockstep', kind: str = 'nroo',
                 gate: Optional[MeasurementGate] = None, max_gap: int = 500, u_wait_s: float = 2.0,
                 actuator: Optional[ActuatorGuard] = None, truth_fin=None):
        self.obs, self.model, self.Ts_ns = obs, model, int(Ts_ns)
        self.mode, self.kind = mode, kind
        self.truth = obs is None
        self.truth_fin = truth_fin if self.truth else None
        # observers with a load model (issues 14, 17) also answer with their load states d^
        self.load_model = getattr(obs, 'load_model', None)
        # ... and, with the fin estimate (estimators.FinScaledInput / FinOnEstimate / TruthFin), every observer
        # kind with F^: the MPC's input gain (contract.FIN_GAIN; the MPC has no copy)
        self.publishes_fin = sends_fin_gain(obs) or self.truth_fin is not None
        self.gate = gate if gate is not None else MeasurementGate()
        self.max_gap, self.u_wait_s = int(max_gap), float(u_wait_s)
        self.cmds = {}            # t_ns -> delta, commands not yet consumed
        self.held_stamps = set()  # samples whose command the sim held (timeout)
        self.u_last = 0.0         # latest command received (0 before any, E14)
        self.u_last_t = None
        self.pending = []         # [(t_ns, y, arrival wall time)], sorted by stamp
        self.answered = {}        # t_ns -> (xhat, cov, d, fin) of the last few answered samples
        self.last_t = None        # stamp of the last estimate
        self.count = 0            # estimates computed (retransmissions not counted)
        self.coast = 0            # estimates in a row not corrected by a measurement
        self.first = True         # nothing estimated yet by this process
        # u(k-1) as the plant applied it (issue 12 item 3); default: the printed limits
        self.actuator = actuator if actuator is not None else ActuatorGuard(self.Ts_ns / 1e9)
        # a (re)start sample outvoted by a consistent pair (issue 12 item 8)
        self.restart_gate = RestartGate(self.gate.gate, window=self.gate.reacquire_samples)
        self.pending_faults = []  # (fault, note) of rejected inputs, said with the next estimate
        self.malformed = 0        # malformed input messages ignored
        self.foreign = 0          # messages of foreign publishers ignored (issue 25; the node tells them)
        self._frozen = None       # (observer copy, [u]) before a run of exact repeats (_frozen_sensor)

    # --- inputs ---------------------------------------------------------------
    def on_command(self, t_ns: int, u: float) -> List[Output]:
        """The MPC's command u(t_ns) (what the plant applies over [t_k, t_k+1))."""
        if t_ns in self.held_stamps:
            return []   # a late answer: the sim had already held the previous command
        self.cmds[t_ns] = u
        if self.u_last_t is None or t_ns >= self.u_last_t:
            self.u_last, self.u_last_t = u, t_ns
        # keep the buffer short: only commands at or after the last answered sample matter
        if len(self.cmds) > CMDS_MAX:
            for t in sorted(self.cmds)[:-CMDS_KEEP]:
                del self.cmds[t]
        return self._drain()

    def on_malformed(self, topic: str, reason: str) -> List[Output]:
        """An input message that could not be converted: ignored, counted, said with the next estimate."""
        self.malformed += 1
        self.pending_faults.append(('malformed_cmd' if topic.endswith('elevator_cmd') else 'malformed_message',
                                    f'malformed {topic} ignored ({self.malformed} so far): {reason}'))
        return []

    def on_sim_status(self, t_ns: int, values: dict) -> List[Output]:
        """The sim's diagnostics values at t_ns: a 'cmd_timeout' names the command it held."""
        held = values.get('held')
        if values.get('fault') != 'cmd_timeout' or not isinstance(held, (int, float)):
            return []
        self.cmds[t_ns] = float(held)   # what the plant applied over [t_k, t_k+1)
        self.held_stamps.add(t_ns)
        if len(self.held_stamps) > CMDS_MAX:
            self.held_stamps = set(sorted(self.held_stamps)[-CMDS_KEEP:])
        self.u_last, self.u_last_t = float(held), t_ns
        return [] if (self.truth and self.truth_fin is None) else self._drain()

    def on_measurement(self, t_ns: int, y, now: float) -> List[Output]:
        """y(t_ns) = [z, theta] (NaN where unreadable) arriving at wall time ``now`` (s)."""
        y = np.asarray(y, float)
        if self.last_t is not None and t_ns < self.last_t and t_ns not in self.answered:
            return [self._diag(t_ns, DIAG_WARN, f'old measurement t = {seconds_from_ns(t_ns):.3f} s after '
                               f't = {seconds_from_ns(self.last_t):.3f} s: ignored', {'fault': 'old_y'})]
        if t_ns in self.answered:  # retransmission: answer again, do not update twice
            xhat, cov, d, fin = self.answered[t_ns]
            return [Estimate(t_ns, xhat, cov, d, fin)]
        if any(e[0] == t_ns for e in self.pending):  # retransmission of a sample still waiting
            return []
        self.pending.append((t_ns, y, now))
        self.pending.sort(key=lambda e: e[0])
        return self._drain()

    def on_foreign(self, topic: str) -> None:
        """A message of a foreign publisher on ``topic`` (the node tells by its GID): never used;
        counted ('foreign_messages' in the status values from now on) and said with the next
        estimate, on the first and every 100th."""
        self.foreign += 1
        if self.foreign % 100 == 1:
            self.pending_faults.append(('foreign_message', f'{topic} from a foreign publisher (not the run\'s '
                                                           f'own node) ignored ({self.foreign} so far)'))

    def on_truth(self, t_ns: int, x, now: float = 0.0) -> List[Output]:
        """observer:=truth: the true state is the estimate; with ``truth_fin`` it waits for
        u(k-1) as a measurement does (``on_measurement``), for F^ (:meth:`_truth_estimate`)."""
        if self.truth_fin is None:
            return self._answer(t_ns, np.asarray(x, float), None)
        return self.on_measurement(t_ns, x, now)

    def bad_truth(self, t_ns: int, reason: str) -> List[Output]:
        return [self._diag(t_ns, DIAG_WARN, f'bad ground truth: {reason}', {'fault': 'bad_truth'})]

    def on_tick(self, now: float) -> List[Output]:
        """Wall-clock tick: measurements that waited ``u_wait_s`` for u(k-1) go ahead."""
        return self._drain(now) if self.pending else []

    # --- estimation ---------------------------------------------------------------
    def _u_for(self, t_ns, waited_out: bool):
        """(u(k-1), fault) for the measurement at t_ns, or None to keep waiting."""
        t_prev = t_ns - self.Ts_ns
        if t_prev in self.cmds:
            return self.cmds[t_prev], None
        if self.mode == 'realtime':
            return self.u_last, None
        if self.last_t is None or self.last_t != t_prev:
            # first sample, or a gap: no command is due for an unanswered sample
            return (0.0 if t_ns == 0 else self.u_last), None
        if waited_out:
            return self.u_last, 'u_prev_missing'
        return None

    def _drain(self, now: Optional[float] = None) -> List[Output]:
        out: List[Output] = []
        while self.pending:
            t_ns, y, t_arr = self.pending[0]
            waited = now is not None and now - t_arr > self.u_wait_s
            r = self._u_for(t_ns, waited)
            if r is None:
                break
            u_prev, fault = r
            self.pending.pop(0)
            out += self._estimate(t_ns, y, u_prev, fault)
        return out

    def _predict_gap(self, gap: int, faults: list, notes: list) -> float:
        """Dropped samples: predict through them on the held command (the answer to last_t)."""
        u_gap = self.cmds.get(self.last_t, self.u_last)
        for _ in range(gap):
            u_gap, _ = self.actuator.apply(u_gap)   # the held command, as the actuator follows it
            self.obs.update(NAN2, u_gap)
        faults.append(f'gap_{gap}')
        notes.append(f'{gap} sample(s) missing before this one: predicted through with u = {u_gap:.6g} rad')
        self.coast += gap
        return u_gap

    def _truth_estimate(self, t_ns, x, u_prev, fault) -> List[Output]:
        """observer:=truth with the fin estimate: x^ = x, F^ from x(k) and u(k-1) as the
        actuator applied it (a gap restarts the estimator's sample chain)."""
        faults = [fault] if fault else []
        notes = []
        started = self.last_t is not None
        if started and t_ns - self.last_t != self.Ts_ns:
            self.truth_fin.forget_history()
        u_prev = self._applied(t_ns, started, u_prev, faults, notes)
        fin = float(self.truth_fin.update(x, u_prev))
        self.cmds.pop(t_ns - self.Ts_ns, None)
        self.answered[t_ns] = (x, None, None, fin)
        if len(self.answered) > ANSWERED_KEEP:
            del self.answered[min(self.answered)]
        self.last_t = t_ns
        self.first = False
        message = '; '.join(notes) if notes else (','.join(faults) if faults else None)
        return self._answer(t_ns, x, ','.join(faults) or None, u_prev=u_prev, message=message, fin=fin)

    def _estimate(self, t_ns, y, u_prev, fault) -> List[Output]:
        """One observer update for y(t_ns) (gap, gate and restart handling around the core)."""
        if self.truth:
            return self._truth_estimate(t_ns, y, u_prev, fault)
        faults = [fault] if fault else []
        notes = []
        started = self.obs.started
        gap = (t_ns - self.last_t) // self.Ts_ns - 1 if started and self.last_t is not None else 0
        if gap > 0:
            self._frozen = None      # a rollback would skip the gap's predictions
        if gap > self.max_gap:
            faults.append('gap_reset')
            notes.append(f'{gap} samples missing (> max_gap_s): re-initialised from this measurement (E15)')
            self.obs.reset()
            self.gate.reset()
            started = False
        elif gap > 0:
            u_prev = self._predict_gap(gap, faults, notes)
        u_prev = self._applied(t_ns, started, u_prev, faults, notes)
        for f, note in self.pending_faults:
            faults.append(f)
            notes.append(note)
        self.pending_faults.clear()
        y_pred = None
        if started:
            x = self.obs.xhat
            if np.all(np.isfinite(x)):
                y_pred = (self.model.C @ self.model.step(x, u_prev))
        accept, reason, reinit = self.gate.check(y, y_pred)
        if not started or reinit:
            self.restart_gate.initialised(y)
        elif self.restart_gate.wrong_init(y, accept, reason):
            # the start sample disagrees with two consistent later ones: it was the outlier
            accept, reinit = True, True
            self.gate.reset()
            faults.append('reinit_consistent_pair')
            notes.append('two consecutive rejected samples agree with each other, not with the start sample: '
                         're-initialised from this one (E15)')
        if reason:
            faults.append(reason)
        if not accept:
            notes.append(f'measurement {reason[:-2].replace("_", "-")} (z = {y[0]:.6g} m, theta = {y[1]:.6g} rad) '
                         'rejected: predicting through it')
        self._frozen_sensor(accept, reason, reinit, started, u_prev, faults, notes)
        if reinit:
            if 'reinit_consistent_pair' not in faults:
                notes.append('re-acquired after a run of rejections: re-initialised from this measurement (E15)')
            self.obs.reset()
        if self.first and t_ns > 0:
            faults.append('restart')
            notes.append(f'started at t = {seconds_from_ns(t_ns):.3f} s with no state: initialised from the first '
                         'measurement (E15: w = q = 0)')
        self.first = False
        xhat = self.obs.update(y if accept else NAN2, u_prev)
        obs_fault = self.obs.last_fault
        if obs_fault and (accept or 'nonfinite_y' not in obs_fault):
            faults.append(obs_fault)
        corrected = accept and self.obs.started and not (obs_fault and 'nonfinite_y' in obs_fault)
        self.coast = 0 if corrected else self.coast + 1
        self.cmds.pop(t_ns - self.Ts_ns, None)
        cov = None if corrected else COAST_COV
        d = self.obs.d if self.load_model is not None else None
        fin = float(self.obs.fin_gain) if self.publishes_fin else None
        self.answered[t_ns] = (xhat, cov, d, fin)
        if len(self.answered) > ANSWERED_KEEP:
            del self.answered[min(self.answered)]
        self.last_t = t_ns
        message = '; '.join(notes) if notes else (','.join(faults) if faults else None)
        return self._answer(t_ns, xhat, ','.join(faults) or None, u_prev=u_prev, message=message, cov=cov, d=d,
                            fin=fin)

    def _frozen_sensor(self, accept, reason, reinit, started, u_prev, faults, notes) -> None:
        """Undo what a frozen sensor taught the observer (issue 24, docs/reliability.md).

        The gate rejects a reading from its ``stale_samples``-th exact repeat; the repeats
        before that were used.  Before the first of them the observer is copied; when the gate
        calls the run stale, that copy comes back and predicts through the accepted repeats on
        their own commands, as if they had been rejected too.  (Measured: kf-wave + forecast,
        Case 2, a 0.3 s frozen reading at t = 10 s, in the graph: 0.67 m from the fault-free run
        at 20 s with the 8 accepted repeats used, 0.047 m with them undone.)  A new reading or a reset forgets the copy; an
        observer that cannot be copied (a user's) keeps the old behaviour."""
        rep = self.gate.repeats
        if reason == 'stale_y':
            if self._frozen is not None:
                obs, us = self._frozen
                self._frozen = None
                self.obs = obs
                for u in us:
                    obs.update(NAN2, u)
                faults.append('stale_rollback')
                notes.append(f'the {len(us)} repeats of this reading used before it were undone: '
                             'predicted through them')
        elif accept and started and not reinit and rep >= 2:
            if self._frozen is None and rep == 2:
                try:
                    self._frozen = (copy.deepcopy(self.obs), [])
                except (TypeError, copy.Error):
                    pass                     # not copyable: the repeats stay used (the gate still rejects)
            if self._frozen is not None:
                self._frozen[1].append(u_prev)
        else:                                # a new reading, a rejection of another kind, a restart
            self._frozen = None

    def _applied(self, t_ns, started, u_prev, faults, notes) -> float:
        """u(k-1) as the actuator applied it (ActuatorGuard); a limited or non-finite command is said."""
        if not started:
            # no state: the plant's angle is 0 at t = 0, unknown after a restart
            self.actuator.reset(0.0 if t_ns == 0 else None)
        u_applied, fault = self.actuator.apply(u_prev)
        if fault:
            faults.append(fault)
            notes.append(f'command {u_prev!r} rad is not what the actuator applies: using {u_applied:.6g} rad')
        return u_applied

    # --- outputs ------------------------------------------------------------------
    def _answer(self, t_ns, xhat, fault, u_prev=None, message=None, cov=None, d=None, fin=None) -> List[Output]:
        self.count += 1
        values = {'k': t_ns // self.Ts_ns, 'kind': self.kind, 'fault': fault or ''}
        if u_prev is not None:
            values['u_prev'] = float(u_prev)
        if not self.truth:
            values['coast_samples'] = self.coast
        if self.foreign:
            values['foreign_messages'] = self.foreign
        return [Estimate(t_ns, xhat, cov, d, fin),
                self._diag(t_ns, DIAG_WARN if fault else DIAG_OK, message or fault or 'ok', values)]

    @staticmethod
    def _diag(t_ns, level, message, values) -> Diagnostic:
        return Diagnostic(t_ns, level, message, values)
