"""Whose message is it: the run's own node or a foreign publisher (issue 25 item 1).

Every contract topic has one publishing node (``contract.TOPICS[t].publisher``:
'sim', 'observer', 'mpc').  A message on it is the run's own when its publisher
GID (taken with the message, ``auv_dive_msgs_py.runtime.gidtake``) belongs, in the ROS graph, to a
publisher of the node with that name; any other publisher on the topic is
foreign: a test tool, a second controller, a hostile node.  Foreign messages
are counted per topic, never count towards what a run expects, never replace
the run's own message for a stamp, and never reach the analysis.

Rules, in order (``Provenance.classify``):

* no GID (the taker fell back to rclpy's own take): own, as before issue 25;
  ``Provenance.blind`` says so once;
* a GID decided before: that decision (a GID is never reused by DDS);
* the GID is not in the graph yet, or its node's name is not yet known
  (discovery of node names lags the endpoints a little): the graph is asked
  again every ``poll_s`` for up to ``settle_s`` (a node that has just
  (re)started sends before the graph lists it: a restarted MPC's first
  diagnostics were recorded as foreign); still unknown: foreign for now, not
  cached, and the graph is asked again for the next message of that GID.  With
  ``defer=True`` the verdict is PENDING instead: the caller keeps the message in
  a ``Pending`` queue, which asks the graph again on every ``retry`` and gives
  each message its verdict once the GID is listed (FOREIGN after ``max_wait_s``
  or at ``flush``): under load a restarted MPC stayed unlisted for over 0.25 s.
  The settle_s wait is then once per publisher: a later message of a GID still
  unlisted is PENDING after one look (an intruder the graph names late would
  otherwise stall the node settle_s per message);
* the graph lists the GID under the contract's node name: own (cached);
* the topic has no publisher of the contract's node name at all (a user's own
  controller with another name): own, not cached (that node is the run's);
* else (another node's publisher beside the contract's node): foreign (cached).

Pure Python: the graph is read through ``lookup(topic) -> [(node_name, gid)]``.
"""
from __future__ import annotations

import time
from typing import Callable, Dict, Iterable, List, Optional, Tuple

from .contract import TOPICS

OWN, FOREIGN, PENDING = 'own', 'foreign', 'pending'
#: How long a node waits for the graph to list a new publisher before calling it foreign (s).
PROVENANCE_SETTLE_S = 0.25
#: How long (s) ``Pending`` holds a message whose publisher the graph does not list yet.
PENDING_MAX_WAIT_S = 5.0
#: What rmw reports for a node whose name it has not learned yet.
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'

Lookup = Callable[[str], Iterable[Tuple[str, bytes]]]


def contract_publisher(topic: str) -> Optional[str]:
    """The node name that publishes ``topic`` by the contract (None: 'user' topics, unknown topics)."""
    spec = TOPICS.get(topic)
    if spec is None or spec.publisher not in ('sim', 'observer', 'mpc'):
        return None
    return spec.publisher


class Provenance:
    """Classifies (topic, publisher GID) as OWN or FOREIGN and counts the foreign messages."""

    def __init__(self, lookup: Lookup, owners: Optional[Dict[str, str]] = None,
                 settle_s: float = 0.0, poll_s: float = 0.005, sleep: Callable[[float], None] = time.sleep):
        self.lookup = lookup
        self.settle_s, self.poll_s, self.sleep = settle_s, poll_s, sleep
        self.owners = dict(owners) if owners is not None else {
            t: p for t in TOPICS if (p := contract_publisher(t)) is not None}
        self.decided: Dict[Tuple[str, bytes], str] = {}
        self.foreign: Dict[str, int] = {}               # topic -> foreign messages seen
        self.foreign_nodes: Dict[str, List[str]] = {}   # topic -> names of the foreign publishers
        self.blind = False                              # some message came without a GID
        self.waited = set()                             # (topic, gid) already given their settle_s wait

    def classify(self, topic: str, gid: Optional[bytes], defer: bool = False) -> str:
        """OWN or FOREIGN; with ``defer``, PENDING for a GID the graph does not list yet
        (nothing counted: the caller asks again through ``Pending``)."""
        owner = self.owners.get(topic)
        if owner is None:
            return OWN
        if gid is None:
            self.blind = True
            return OWN
        key = (topic, bytes(gid))
        got = self.decided.get(key)
        if got is None:
            got = self._resolve(topic, key[1], owner, defer)
        if got == FOREIGN:
            self.count_foreign(topic)
        return got

    def count_foreign(self, topic: str) -> None:
        """One more foreign message on ``topic`` (classify's, or a held one given up on)."""
        self.foreign[topic] = self.foreign.get(topic, 0) + 1

    def _publishers(self, topic: str, gid: bytes, settle_s: float):
        """The topic's (node, gid) publishers and the names of ``gid``'s node, waiting up to
        ``settle_s`` for the graph to list ``gid`` under a known name."""
        waited = 0.0
        while True:
            pubs = [(str(name), bytes(g)[:len(gid)]) for name, g in self.lookup(topic)]
            names = [name for name, g in pubs if g == gid]
            if (names and names[0] != UNKNOWN_NODE) or waited >= settle_s:
                return pubs, names
            self.sleep(self.poll_s)
            waited += self.poll_s

    def _resolve(self, topic: str, gid: bytes, owner: str, defer: bool = False) -> str:
        # with defer the message is held, not lost: the settle_s wait once per publisher, then
        # one look per message (an unlisted intruder would otherwise cost settle_s per message)
        settle = 0.0 if defer and (topic, gid) in self.waited else self.settle_s
        pubs, names = self._publishers(topic, gid, settle)
        if defer and settle > 0:
            self.waited.add((topic, gid))
        if not names or names[0] == UNKNOWN_NODE:
            # not in the graph yet / name not known yet: asked again next time
            return PENDING if defer else FOREIGN
        if names[0] == owner:
            self.decided[(topic, gid)] = OWN
            return OWN
        if not any(name in (owner, UNKNOWN_NODE) for name, _ in pubs):
            return OWN   # no node of the contract's name on the topic: this publisher is the run's
        self.decided[(topic, gid)] = FOREIGN
        seen = self.foreign_nodes.setdefault(topic, [])
        if names[0] not in seen:
            seen.append(names[0])
        return FOREIGN

    def summary(self) -> Dict[str, int]:
        """{topic: foreign messages} (only topics that had some)."""
        return {t: n for t, n in sorted(self.foreign.items()) if n}

    def line(self, who: str) -> Optional[str]:
        """One stderr line naming the foreign traffic seen, or None."""
        s = self.summary()
        if not s:
            return None
        parts = []
        for t, n in s.items():
            nodes = self.foreign_nodes.get(t)
            parts.append(f'{t} {n}' + (f" (from {', '.join(repr(x) for x in nodes)})" if nodes else ''))
        return (f'{who}: foreign messages ignored (not from the run\'s own node): ' + ', '.join(parts))


class Pending:
    """Messages whose publisher the graph did not list yet, held until it does.

    ``add`` a message ``Provenance.classify(..., defer=True)`` called PENDING;
    ``retry`` (called from the node's loop) asks the graph again, without
    waiting, and returns ``[(verdict, topic, item)]`` in arrival order for the
    messages decided now: OWN or FOREIGN once the GID is listed, FOREIGN after
    ``max_wait_s``; a message is never lost and never given two verdicts.
    ``flush`` decides the rest (FOREIGN if still unlisted), at close.
    """

    def __init__(self, prov: Provenance, max_wait_s: float = PENDING_MAX_WAIT_S,
                 clock: Callable[[], float] = time.monotonic):
        self.prov, self.max_wait_s, self.clock = prov, max_wait_s, clock
        self.items: List[Tuple[float, str, bytes, object]] = []   # (arrived, topic, gid, item)

    def __len__(self) -> int:
        return len(self.items)

    def add(self, topic: str, gid: bytes, item: object) -> None:
        self.prov.waited.add((topic, bytes(gid)))   # retry asks the graph without waiting
        self.items.append((self.clock(), topic, bytes(gid), item))

    def retry(self, final: bool = False) -> List[Tuple[str, str, object]]:
        if not self.items:
            return []
        now, out, keep = self.clock(), [], []
        verdicts: Dict[Tuple[str, bytes], str] = {}
        prov = self.prov
        for arrived, topic, gid, item in self.items:
            key = (topic, gid)
            v = verdicts.get(key)
            if v is None:
                v = prov.classify(topic, gid, defer=True)   # held keys had their wait: one look
                if v == PENDING and (final or now - arrived >= self.max_wait_s):
                    v = FOREIGN
                    prov.count_foreign(topic)
                verdicts[key] = v
            elif v == FOREIGN:
                prov.count_foreign(topic)
            if v == PENDING:
                keep.append((arrived, topic, gid, item))
            else:
                out.append((v, topic, item))
        self.items = keep
        return out

    def flush(self) -> List[Tuple[str, str, object]]:
        return self.retry(final=True)
