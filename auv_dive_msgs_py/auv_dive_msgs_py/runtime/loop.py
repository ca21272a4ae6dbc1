"""The run loop every node of the graph shares: SIGINT/SIGTERM/SIGHUP as a flag, the entry
point wrapper (BadInput -> exit 2), the wait for matched subscribers and the
answering loop of the observer and MPC nodes.  rclpy is imported inside the
functions that need it.
"""
from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Dict, Optional

from auv_dive_msgs_py.runtime.blas import pin_blas_threads
from auv_dive_msgs_py.runtime.heap import freeze_startup
from auv_dive_msgs_py.scenario.errors import BadInput, as_integer
from auv_dive_msgs_py.runtime.ros_env import ensure_ros_env
from auv_dive_msgs_py.runtime.params import check_ros_args, setup_params


class Shutdown(Exception):
    """Raised inside the spin loop when SIGINT/SIGTERM arrived."""


class StopFlag:
    """SIGINT/SIGTERM/SIGHUP (a closing terminal) set a flag instead of raising KeyboardInterrupt anywhere,
    so a node can finish what it is doing (close a bag, flush) and exit 0."""

    def __init__(self):
        self.signum: Optional[int] = None
        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(s, self._handler)

    def _handler(self, signum, frame):
        self.signum = signum

    def __bool__(self):
        return self.signum is not None


#: Environment variable: a directory; each node then runs under cProfile and leaves PROG.prof there.
PROFILE_ENV = 'AUV_DIVE_PROFILE'

#: Signal that makes a node write every thread's Python stack to stderr and go on (``kill -USR1 PID``);
#: the launcher sends it to a node that let SIGINT go unanswered, before SIGTERM.
STACKS_SIGNAL = signal.SIGUSR1
#: Wall seconds the rclpy teardown (executor, node, context) may take once the node's own work is
#: done (the recorder's bag closed): past it the node writes every stack to stderr and exits with
#: the code of its run, without the rest of the teardown (``_bounded_teardown``).
TEARDOWN_S = 3.0


def node_main(prog: str, build: Callable, args=None) -> int:
    """Run a node: ``build(rclpy_args, stop) -> node`` with ``node.run(stop) -> int``.

    Exit 2 with one line ``prog: reason`` on stderr for BadInput (bad
    parameter values included); 0 after a clean stop by SIGINT/SIGTERM.
    rclpy's own signal handlers are not installed: the node decides when to
    stop (the recorder must close its bag first).
    """
    ensure_ros_env()
    pin_blas_threads()      # tiny matrices: a second BLAS thread only costs (blas.py)
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    argv = sys.argv if args is None else args
    stop = StopFlag()
    # the C-level dump works while the main thread is blocked inside rclpy with the GIL held
    faulthandler.register(STACKS_SIGNAL, file=sys.stderr, all_threads=True, chain=False)
    node = None
    rc = 1      # an exception of our own code: its traceback, then exit 1
    try:
        check_ros_args(argv)
        try:
            rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        except Exception as e:  # malformed --ros-args
            raise BadInput(f'bad ROS arguments: {str(e).splitlines()[0] if str(e) else e}') from None
        node = build(argv, stop)
        freeze_startup()        # the collector's passes off the start-up heap (heap.py)
        prof_dir = os.environ.get(PROFILE_ENV, '')
        if not prof_dir:
            rc = int(node.run(stop) or 0)
        else:
            # a benchmark aid (issue 16): the run loop under cProfile, stats to DIR/PROG.prof
            import cProfile
            prof = cProfile.Profile()
            try:
                rc = int(prof.runcall(node.run, stop) or 0)
            finally:
                prof.dump_stats(os.path.join(prof_dir, f'{prog}.prof'))
    except BadInput as e:
        print(f'{prog}: {e}', file=sys.stderr, flush=True)
        rc = 2
    finally:
        if node is not None:
            node.close()   # the node's own files (the recorder's bag): not bounded
        _bounded_teardown(prog, node, rclpy, rc)
    return rc


def _bounded_teardown(prog: str, node, rclpy, rc: int) -> None:
    """``_teardown`` within TEARDOWN_S wall seconds, else the stacks on stderr and exit ``rc``.

    The node's work is done here, so a teardown stuck inside rclpy or the middleware must
    neither hold the process until the launcher's SIGKILL nor change what the run reports.
    A watchdog thread does the exit if the stuck call released the GIL; if it holds it
    (no Python thread can run), faulthandler's C thread dumps the stacks at 2 TEARDOWN_S
    and exits 1."""
    sys.stdout.flush()
    sys.stderr.flush()
    done = threading.Event()

    def watchdog():
        if done.wait(TEARDOWN_S):
            return
        print(f'{prog}: rclpy teardown still running after {TEARDOWN_S:g} s: exiting {rc} without it '
              f'(stacks follow)', file=sys.stderr, flush=True)
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        sys.stderr.flush()
        os._exit(rc)

    threading.Thread(target=watchdog, name='teardown-watchdog', daemon=True).start()
    faulthandler.dump_traceback_later(2 * TEARDOWN_S, exit=True, file=sys.stderr)
    try:
        _teardown(node, rclpy)
    finally:
        done.set()
        faulthandler.cancel_dump_traceback_later()


def _teardown(node, rclpy) -> None:
    """The executor's shutdown, destroy_node() and rclpy's shutdown: best effort, as the
    process ends."""
    ex = getattr(node, 'ex', None)
    steps = [] if ex is None else [lambda: ex.shutdown(timeout_sec=0)]
    if node is not None:
        steps.append(node.destroy_node)
    for step in steps + [rclpy.try_shutdown]:
        try:
            step()
        except Exception:  # pragma: no cover - best effort at exit
            pass


def env_flag(name: str) -> bool:
    return os.environ.get(name, '') not in ('', '0', 'false', 'False')


#: Environment variable choosing the executor of every node: 'events' (default) or 'single'.
EXECUTOR_ENV = 'AUV_DIVE_EXECUTOR'
EXECUTORS = ('events', 'single')


def executor_kind(mode: str = 'lockstep') -> str:
    """The executor for a node in ``mode``: ``AUV_DIVE_EXECUTOR`` (events|single) if set
    (BadInput for an unknown name), else the EventsExecutor in lockstep and the
    SingleThreadedExecutor in real time.

    Why the split: on the EventsExecutor a plain subscriber of a real-time run saw 11
    of 403 estimates missing on an idle machine (messages the node never handled); in
    lockstep such a loss is asked for again (the sim retransmits y(k)), in real time
    it is not.  The recorder, which cannot ask again, always takes the
    SingleThreadedExecutor (``message_info=True``)."""
    kind = os.environ.get(EXECUTOR_ENV, '').strip().lower()
    if not kind:
        return 'events' if mode == 'lockstep' else 'single'
    if kind not in EXECUTORS:
        raise BadInput(f"{EXECUTOR_ENV}={kind!r}: choose from {', '.join(EXECUTORS)}")
    return kind


def make_executor(node, prog: str = '', message_info: bool = False):
    """An executor spinning ``node``: rclpy's EventsExecutor, else the SingleThreadedExecutor.

    The EventsExecutor (rclpy.experimental, C++) turns a message around in about a
    third of the SingleThreadedExecutor's time (issue 16: 136 vs 372 us median
    round trip between two processes), which is most of a lockstep step.  Only
    ``spin_once(timeout_sec=...)`` is used: in these pip wheels its ``spin()``
    delivered no callbacks.  If it cannot be built or take the node (an earlier
    session saw 'SystemError: null argument to internal routine' at start), the
    node says so on stderr and falls back to the SingleThreadedExecutor;
    ``AUV_DIVE_EXECUTOR=single`` chooses that one outright.  A node whose callbacks
    take the MessageInfo (``message_info=True``: the recorder's publish times) always
    gets the SingleThreadedExecutor: the EventsExecutor raises that SystemError at
    the first such callback (probed: two-argument callbacks, raw or not).
    """
    from rclpy.executors import SingleThreadedExecutor
    if executor_kind(getattr(node, 'mode', 'lockstep')) == 'events' and not message_info:
        try:
            from rclpy.experimental import EventsExecutor
            ex = EventsExecutor()
            ex.add_node(node)
            node.executor_kind = 'events'
            return ex
        except (ImportError, SystemError, RuntimeError, TypeError, AttributeError) as e:
            print(f"{prog or node.get_name()}: EventsExecutor unavailable ({type(e).__name__}: {e}): "
                  "using the SingleThreadedExecutor", file=sys.stderr, flush=True)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    node.executor_kind = 'single'
    return ex


def wait_matched(pubs, n: int, timeout_s: float, stop) -> list:
    """Wait (wall, at most timeout_s) until each publisher in ``pubs`` has ``n`` matched
    subscriptions (the first of them) or 1 (the others, e.g. diagnostics).

    A node restarted in a running lockstep graph calls this before it answers
    anything: its new writers are matched by each reader independently, and an
    answer sent before the recorder matched would be missing from the bag.
    Returns what was still missing at the timeout (empty = all matched).
    """
    t_end = time.monotonic() + timeout_s
    while True:
        need = [(p.topic_name, p.get_subscription_count(), n if i == 0 else 1)
                for i, p in enumerate(pubs)]
        need = [x for x in need if x[1] < x[2]]
        if not need or stop or time.monotonic() > t_end:
            return need
        time.sleep(0.02)


class AnsweringNode:
    """Run loop shared by the observer and MPC nodes (mixin for an rclpy Node).

    The node answers each input sample with an output stamped like it.  In a
    lockstep graph it first waits until its outputs are matched (so a restarted
    node loses nothing from the bag), then answers only the newest of the samples
    queued while it was starting: the sim gave up on the older ones.
    Needs ``self.pub``, ``self.diag``, ``self.expect_subscribers``, ``self.mode``
    and ``self._answer(item)``; the input callback must append ``(t_ns, item)``
    (the sample's stamp and what ``_answer`` takes) to ``self._drain_queue`` while
    it is a list.  The inputs are ``self.inputs`` (``owninputs.OwnInputs``: the run's
    own publishers only, issue 25), spun by this loop with the executor (timers,
    /clock, the reference, parameter services) after each wait.
    """

    _drain_queue = None
    _report_timer = None
    #: Wall seconds between two readiness statuses (until the node's first input).
    REPORT_PERIOD_S = 0.25

    def _start_readiness_reports(self, pubs, name: str):
        """Until the first input, publish on ``self.diag`` every REPORT_PERIOD_S wall
        seconds how many subscriptions each writer in ``pubs`` has matched
        (``convert.readiness_msg``): the sim starts the run only when they cover
        every reader it sees (a periodic status, not one on change: the sim's own
        diagnostics reader may match after a change).  A steady-clock timer: under
        use_sim_time there is no /clock before the run."""
        from rclpy.clock import Clock, ClockType
        self._report_pubs, self._report_name = list(pubs), name
        self._report_timer = self.create_timer(self.REPORT_PERIOD_S, self._report_matched,
                                               clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _report_matched(self):
        from auv_dive_msgs_py.interface import convert as cv
        self.diag.publish(cv.readiness_msg(self._report_name, self._report_pubs))

    def _on_matched(self):
        """Called once the outputs are matched, before the first answer (a hook)."""

    def _input_seen(self):
        """The first input arrived: the run is on, no more readiness statuses."""
        if self._report_timer is not None:
            self.destroy_timer(self._report_timer)
            self._report_timer = None

    def _setup(self, node_params: Dict[str, Any]) -> Dict[str, Any]:
        """The parameters of an answering node (``setup_params`` + ``expect_subscribers``)."""
        self.sc, self.mode, p = setup_params(self, node_params)
        # > 0: before answering, wait until the output topic has this many matched
        # subscribers (the launcher sets it, so a restarted node loses nothing)
        self.expect_subscribers = as_integer('expect_subscribers', p['expect_subscribers'], lo=0)
        return p

    def _spin(self, timeout_sec: float) -> None:
        """The inputs (GID taker, held messages) up to ``timeout_sec``, then one executor event.

        The executor runs one event per ``spin_once`` (~75 us even when idle, EventsExecutor):
        once per wake keeps up with its one /clock per step, timers and parameter services."""
        self.inputs.spin_once(timeout_sec)
        self.ex.spin_once(timeout_sec=0)

    def run(self, stop) -> int:
        self.ex = make_executor(self)
        if self.expect_subscribers > 0 and self.mode == 'lockstep':
            missing = wait_matched([self.pub, self.diag], self.expect_subscribers, 30.0, stop)
            if missing:
                print(f'{self.get_name()}: answering although not matched yet: ' + ', '.join(
                    f'{t} {have}/{want} subscribers' for t, have, want in missing), file=sys.stderr, flush=True)
            self._on_matched()
            self._drain_queue, t_end = [], time.monotonic() + 0.2
            while not stop and time.monotonic() < t_end:
                self._spin(0.02)
            queued, self._drain_queue = self._drain_queue, None
            if queued:
                self._answer(max(queued, key=lambda e: e[0])[1])
        while not stop:
            self._spin(0.05)
        return 0

    def close(self):
        """The input taker, and one stderr line naming the foreign messages ignored (if any);
        node_main shuts the executor down."""
        inputs, self.inputs = getattr(self, 'inputs', None), None
        if inputs is None:
            return
        inputs.close()
        line = inputs.line()
        if line:
            print(line, file=sys.stderr, flush=True)


class RawTaker:
    """Takes the messages of raw subscriptions straight from their rcl handles (issue 16).

    The SingleThreadedExecutor's Python machinery (wait-set building, callback-group
    checks, a task per message) cost the recorder ~0.2 ms per message, more CPU than
    any other node of a lockstep step.  This does what its ``spin_once`` calls do for
    ``subs`` and nothing else: one wait, then one message from each ready subscription,
    in ``subs`` order (the executor's order too, so messages of a backlog reach the
    callbacks interleaved as before), each callback called with ``(data, info)``.
    The node's other entities (parameter services, the sim-time clock) are left to
    the executor: spin it now and then.  Built from rclpy's own wait-set binding (as
    ``rclpy.wait_for_message`` uses it); AttributeError/ImportError if that is missing.
    """

    def __init__(self, node, subs):
        from contextlib import ExitStack

        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        self.subs = [(s.handle, s.msg_type, cb) for s, cb in subs]
        self._stack = ExitStack()
        # the handles stay in use (not destroyable) while this takes from them
        self._stack.enter_context(node.context.handle)
        for h, _, _ in self.subs:
            self._stack.enter_context(h)
        self.ws = _rclpy.WaitSet(len(self.subs), 0, 0, 0, 0, 0, node.context.handle)

    def spin_once(self, timeout_sec: float) -> int:
        """Wait up to ``timeout_sec`` for messages; deliver one per ready subscription; how many."""
        ws = self.ws
        ws.clear_entities()
        for h, _, _ in self.subs:
            ws.add_subscription(h)
        ws.wait(int(timeout_sec * 1e9))
        ready = ws.get_ready_entities('subscription')
        n = 0
        if ready:
            for h, cls, cb in self.subs:
                if h.pointer in ready:
                    r = h.take_message(cls, True)
                    if r is not None:
                        cb(*r)
                        n += 1
        return n

    def close(self) -> None:
        self._stack.close()
