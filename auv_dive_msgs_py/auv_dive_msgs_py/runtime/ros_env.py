"""ROS 2 environment set-up for pip-installed rclpy (SPEC s6).

rclpy and the interface packages come from pip wheels into the venv, so the
ament index lives under ``sys.prefix/share``; ament_index (and therefore
rclpy's type support lookup) only finds it when AMENT_PREFIX_PATH names that
prefix.  The colcon workspace ``<repo>/ros2_ws/install/<pkg>`` prefixes are
added too, so ``ros2 run``-style executables and this package's resources are
found.  Call :func:`ensure_ros_env` before ``import rclpy``.

Pure standard library: importable without rclpy.
"""
from __future__ import annotations

import os
import random
import sys
from pathlib import Path
from typing import Dict, List, Optional

_AMENT = 'AMENT_PREFIX_PATH'

#: The Fast DDS profile of the project's processes (why: the file's comment, docs/graph.md).
DDS_PROFILE = str(Path(__file__).with_name('dds_profile.xml'))
#: Fast DDS 2.x reads the first, 3.x the second: a user's own file under either is kept.
DDS_PROFILE_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def _candidate_dirs() -> List[Path]:
    """This file's directory chain, both as given and with symlinks resolved.

    The module is imported from an editable install (source tree) and from a
    colcon ``--symlink-install`` (``install/<pkg>/lib/.../site-packages``,
    possibly a symlink into the source tree): walking both chains finds the
    repository root in either case.
    """
    here = Path(os.path.abspath(__file__))
    chains = [here.parent, *here.parents]
    try:
        real = here.resolve()
        chains += [real.parent, *real.parents]
    except OSError:  # pragma: no cover - broken symlink chain
        pass
    seen: List[Path] = []
    for p in chains:
        if p not in seen:
            seen.append(p)
    return seen


def find_workspace_install() -> Optional[Path]:
    """The colcon install directory ``<repo>/ros2_ws/install``, or None.

    ``AUV_DIVE_WS_INSTALL`` overrides the search (useful for a relocated
    workspace).
    """
    override = os.environ.get('AUV_DIVE_WS_INSTALL')
    if override:
        p = Path(override)
        return p if p.is_dir() else None
    for d in _candidate_dirs():
        # Imported from inside an install tree: .../ros2_ws/install/<pkg>/lib/...
        if d.name == 'install' and (d / '.colcon_install_layout').exists():
            return d
        cand = d / 'ros2_ws' / 'install'
        if cand.is_dir():
            return cand
    return None


def workspace_prefixes() -> List[str]:
    """Package prefixes ``ros2_ws/install/<pkg>`` that exist (isolated layout)."""
    inst = find_workspace_install()
    if inst is None:
        return []
    out = []
    for p in sorted(inst.iterdir()):
        # An isolated colcon prefix has share/<pkg>; skips COLCON_IGNORE etc.
        if p.is_dir() and (p / 'share').is_dir():
            out.append(str(p))
    return out


def ensure_ros_env(environ: Optional[Dict[str, str]] = None) -> Dict[str, str]:
    """Append missing prefixes to AMENT_PREFIX_PATH (never removes or reorders), and name
    the project's Fast DDS profile (``DDS_PROFILE``) unless either variable of
    ``DDS_PROFILE_VARS`` is set (an empty one: no profile).

    Adds ``sys.prefix`` (the venv holding the rclpy wheels) and every colcon
    install prefix of ``<repo>/ros2_ws/install``.  A user's existing entries
    keep their order and precedence.  Works on ``os.environ`` by default (so
    call it before importing rclpy); pass a dict to prepare a child process
    environment instead.  Returns the mapping it changed.
    """
    env = os.environ if environ is None else environ
    current = [p for p in env.get(_AMENT, '').split(os.pathsep) if p]
    norm = {os.path.normpath(p) for p in current}
    for p in [sys.prefix, *workspace_prefixes()]:
        if os.path.normpath(p) not in norm:
            current.append(p)
            norm.add(os.path.normpath(p))
    env[_AMENT] = os.pathsep.join(current)
    if not any(v in env for v in DDS_PROFILE_VARS):   # set, even empty: the user's choice
        env[DDS_PROFILE_VARS[0]] = DDS_PROFILE
    return env


def new_domain_id() -> int:
    """A random ROS_DOMAIN_ID in 1..101 for test isolation (0 is the default, avoided).

    1..101 are valid for every RMW port mapping on Linux (ports stay < 32768).
    """
    return random.SystemRandom().randint(1, 101)


def isolated_env(domain_id: int, base: Optional[Dict[str, str]] = None) -> Dict[str, str]:
    """A copy of ``os.environ`` (or ``base``) for a child process on its own DDS domain.

    Sets ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST so
    concurrent runs cannot see each other and nothing leaves the host, and
    makes sure AMENT_PREFIX_PATH is complete.
    """
    if not (0 <= int(domain_id) <= 232):
        from auv_dive_msgs_py.scenario.errors import BadInput
        raise BadInput(f'ROS_DOMAIN_ID {domain_id!r} is outside 0..232')
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(int(domain_id))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    ensure_ros_env(env)
    return env
