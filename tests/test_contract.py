"""Topic contract, time base, ROS env set-up and message <-> numpy conversion (SPEC s4)."""
import math
import os
import struct
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_dive_msgs_py.interface import contract as k
from auv_dive_msgs_py.runtime import ros_env
from auv_dive_msgs_py.scenario.errors import BadInput

ros_env.ensure_ros_env()
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from auv_dive_msgs_py.interface import convert as c  # noqa: E402


def bits(v):
    return struct.pack('<d', float(v))


def same_bits(a, b):
    a = np.asarray(a, dtype=np.float64).ravel()
    b = np.asarray(b, dtype=np.float64).ravel()
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def wire(msg):
    """Serialise with rclpy and deserialise into a fresh message."""
    return deserialize_message(serialize_message(msg), type(msg))


# --- contract ----------------------------------------------------------------------
SPEC_S4 = {
    '/clock': 'rosgraph_msgs/msg/Clock',
    '/auv/measurement': 'geometry_msgs/msg/PoseWithCovarianceStamped',
    '/auv/state_estimate': 'nav_msgs/msg/Odometry',
    '/auv/elevator_cmd': 'sensor_msgs/msg/JointState',
    '/auv/ground_truth': 'nav_msgs/msg/Odometry',
    '/auv/wave_wrench': 'geometry_msgs/msg/WrenchStamped',
    '/auv/reference': 'geometry_msgs/msg/PoseStamped',
    '/auv/mpc/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/auv/observer/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/auv/sim/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/auv/sea_surface': 'geometry_msgs/msg/PointStamped',
    '/auv/wave_estimate': 'geometry_msgs/msg/WrenchStamped',
    # not in SPEC s4: the observer's load states for the MPC (issue 14/17, docs/notes/disturb.md)
    '/auv/disturbance_state': 'sensor_msgs/msg/JointState',
}


def test_topic_table_matches_spec():
    assert {n: t.type for n, t in k.TOPICS.items()} == SPEC_S4
    assert (k.CLOCK, k.MEASUREMENT, k.STATE_ESTIMATE, k.ELEVATOR_CMD, k.GROUND_TRUTH,
            k.WAVE_WRENCH, k.REFERENCE, k.MPC_DIAGNOSTICS, k.OBSERVER_DIAGNOSTICS,
            k.SIM_DIAGNOSTICS, k.SEA_SURFACE, k.WAVE_ESTIMATE, k.DISTURBANCE_STATE) == tuple(SPEC_S4)
    assert k.WORLD_FRAME == 'odom_ned' and k.BODY_FRAME == 'base_link_frd'
    for name, spec in k.TOPICS.items():
        cls = k.type_class(spec.type)
        assert cls.__name__ == spec.type.split('/')[-1]
        assert spec.publisher in ('sim', 'observer', 'mpc', 'user')


def test_qos_profiles():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
    for name in k.TOPICS:
        p = k.qos_profile(name)
        assert p.reliability == ReliabilityPolicy.RELIABLE
        assert p.history == HistoryPolicy.KEEP_LAST
        if name == k.REFERENCE:
            assert p.durability == DurabilityPolicy.TRANSIENT_LOCAL and p.depth == 1
        else:
            assert p.durability == DurabilityPolicy.VOLATILE and p.depth >= 10
    with pytest.raises(BadInput):
        k.qos_profile('/not/a/topic')


def test_contract_imports_without_rclpy():
    code = ("import sys; sys.modules['rclpy'] = None\n"
            "import auv_dive_msgs_py.interface.contract as k, auv_dive_msgs_py.runtime.ros_env as e\n"
            "assert k.TOPICS[k.REFERENCE].qos.durability == 'transient_local'\n"
            "assert k.sample_ns(3, k.ts_to_ns(0.01)) == 30_000_000\n")
    subprocess.run([sys.executable, '-c', code], check=True, timeout=60)


def test_type_class_errors():
    with pytest.raises(BadInput):
        k.type_class('not_a_type')
    with pytest.raises(BadInput):
        k.type_class('nonexistent_pkg_xyz/msg/Foo')
    assert k.type_class('nav_msgs/Odometry').__name__ == 'Odometry'


# --- time base ----------------------------------------------------------------------
def test_sample_instants_are_exact_integers():
    Ts_ns = k.ts_to_ns(0.01)
    assert Ts_ns == 10_000_000 and isinstance(Ts_ns, int)
    assert k.ts_to_ns(0.1) == 100_000_000 and k.ts_to_ns(1e-9) == 1
    for kk in (0, 1, 7, 999, 6000, 360_000):
        t = k.sample_ns(kk, Ts_ns)
        assert t == kk * 10_000_000 and k.sample_index(t, Ts_ns) == kk
        sec, nsec = k.stamp_from_ns(t)
        assert sec == kk // 100 and nsec == (kk % 100) * 10_000_000
    # summing 0.01 s in floating point drifts off the grid; k * Ts_ns cannot
    acc = 0.0
    for _ in range(6000):
        acc += 0.01
    assert acc != 60.0 and k.sample_ns(6000, Ts_ns) == 60 * 10**9
    with pytest.raises(BadInput):
        k.sample_index(15_000_000, Ts_ns)
    for bad in (0.0, -0.01, 1.5e-10, float('nan'), 'x'):
        with pytest.raises(BadInput):
            k.ts_to_ns(bad)


def test_stamp_conversions_negative_and_stamp_objects():
    assert k.stamp_from_ns(-1) == (-1, 999_999_999)
    assert k.stamp_from_ns(-1_700_000_000) == (-2, 300_000_000)
    t = c.stamp_msg(-1_700_000_000)
    assert k.ns_from_stamp(t) == -1_700_000_000
    assert k.ns_from_seconds(1.7) == 1_700_000_000
    assert k.seconds_from_ns(1_700_000_000) == 1.7
    with pytest.raises(BadInput):
        k.stamp_from_ns(2**31 * 10**9)


# --- ros_env --------------------------------------------------------------------------
def test_ensure_ros_env_appends_without_clobbering(tmp_path):
    env = {'AMENT_PREFIX_PATH': os.pathsep.join(['/opt/user/a', '/opt/user/b'])}
    ros_env.ensure_ros_env(env)
    parts = env['AMENT_PREFIX_PATH'].split(os.pathsep)
    assert parts[:2] == ['/opt/user/a', '/opt/user/b']
    assert sys.prefix in parts
    for p in ros_env.workspace_prefixes():
        assert p in parts
    again = dict(env)
    ros_env.ensure_ros_env(again)
    assert again == env  # idempotent, no duplicates
    env2 = {}
    ros_env.ensure_ros_env(env2)
    assert env2['AMENT_PREFIX_PATH'].split(os.pathsep)[0] == sys.prefix
    assert env2['FASTRTPS_DEFAULT_PROFILES_FILE'] == ros_env.DDS_PROFILE


@pytest.mark.parametrize('var', ros_env.DDS_PROFILE_VARS)
@pytest.mark.parametrize('value', ['/home/user/my_profile.xml', ''])
def test_a_users_dds_profile_is_kept(var, value):
    """A profile file the user names (under either Fast DDS variable) is theirs; an empty
    variable means no profile at all: the project's is not added beside it."""
    env = {var: value}
    ros_env.ensure_ros_env(env)
    assert env[var] == value and [v for v in ros_env.DDS_PROFILE_VARS if v in env] == [var]


def test_the_dds_profile_changes_only_the_two_timings():
    """The default participant announces 20 times 100 ms apart and the default writer's
    heartbeat is 100 ms (docs/graph.md); nothing else is set (QoS stay the contract's)."""
    import xml.etree.ElementTree as ET

    ns = {'d': 'http://www.eprosima.com'}
    root = ET.parse(ros_env.DDS_PROFILE).getroot()
    profiles = root.find('d:profiles', ns)
    assert [(e.tag.split('}')[1], e.get('is_default_profile')) for e in profiles] == [
        ('participant', 'true'), ('data_writer', 'true')]
    ia = profiles.find('d:participant/d:rtps/d:builtin/d:discovery_config/d:initialAnnouncements', ns)
    assert int(ia.find('d:count', ns).text) == 20
    assert (ia.find('d:period/d:sec', ns).text, ia.find('d:period/d:nanosec', ns).text) == ('0', '100000000')
    hb = profiles.find('d:data_writer/d:times/d:heartbeatPeriod', ns)
    assert (hb.find('d:sec', ns).text, hb.find('d:nanosec', ns).text) == ('0', '100000000')
    leaves = [e.tag.split('}')[1] for e in root.iter() if len(e) == 0]
    assert sorted(leaves) == ['count', 'nanosec', 'nanosec', 'sec', 'sec']


def test_fast_dds_loads_the_profile_without_a_parse_error():
    """A participant and a writer made under the profile: Fast DDS says nothing on stderr
    (a tag it does not know is an 'XMLPARSER Error' line there and the whole file is ignored)."""
    code = ("import rclpy; rclpy.init(); n = rclpy.create_node('profile_check');"
            "from std_msgs.msg import String; n.create_publisher(String, 'profile_check', 10);"
            "n.destroy_node(); rclpy.shutdown(); print('ok')")
    env = ros_env.isolated_env(ros_env.new_domain_id(), base={k: v for k, v in os.environ.items()
                                                               if k not in ros_env.DDS_PROFILE_VARS})
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == ros_env.DDS_PROFILE
    p = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and p.stdout.strip() == 'ok', p.stderr
    assert 'XMLPARSER' not in p.stderr and 'rror' not in p.stderr, p.stderr


def test_workspace_install_found_from_source_tree():
    inst = ros_env.find_workspace_install()
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    expected = os.path.join(repo, 'ros2_ws', 'install')
    if os.path.isdir(expected):
        assert inst is not None and os.path.samefile(inst, expected)
        for p in ros_env.workspace_prefixes():
            assert os.path.isdir(os.path.join(p, 'share'))


def test_domain_ids_and_isolated_env():
    ids = {ros_env.new_domain_id() for _ in range(300)}
    assert min(ids) >= 1 and max(ids) <= 101 and len(ids) > 50
    before = dict(os.environ)
    env = ros_env.isolated_env(42)
    assert dict(os.environ) == before  # a copy: the caller's environment is untouched
    assert env['ROS_DOMAIN_ID'] == '42'
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert sys.prefix in env['AMENT_PREFIX_PATH'].split(os.pathsep)
    with pytest.raises(BadInput):
        ros_env.isolated_env(500)


# --- pitch quaternion ------------------------------------------------------------------
EDGE_PITCH = [0.0, -0.0, 1e-300, -1e-300, 0.3, -0.3, -1.2, math.pi / 2, -math.pi / 2,
              math.pi / 2 - 1e-12, -math.pi / 2 + 1e-12, math.nextafter(math.pi / 2, 0),
              math.radians(30), -math.radians(89.999), 3.0, -3.0]


def check_pitch(theta):
    q = c.pitch_to_quaternion(theta)
    assert q[0] == 0.0 and q[2] == 0.0 and abs(math.hypot(q[1], q[3]) - 1) < 1e-15
    got = c.quaternion_to_pitch(*q)
    assert abs(got - theta) <= math.ulp(theta) + 1e-300  # never more than one ulp
    assert bits(got) == bits(c.pitch_as_transported(theta))
    assert c.pitch_to_quaternion(got) == q                 # re-encodes to the same quaternion
    assert bits(c.quaternion_to_pitch(*c.pitch_to_quaternion(got))) == bits(got)  # idempotent
    return got


@pytest.mark.parametrize('theta', EDGE_PITCH)
def test_pitch_quaternion_edges(theta):
    check_pitch(theta)


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=-math.pi / 2, max_value=math.pi / 2, allow_nan=False))
def test_pitch_quaternion_property(theta):
    check_pitch(theta)


def test_pitch_mostly_exact():
    rng = np.random.default_rng(3)
    th = rng.uniform(-math.pi / 2, math.pi / 2, 20000)
    exact = np.mean([c.quaternion_to_pitch(*c.pitch_to_quaternion(t)) == t for t in th])
    assert exact > 0.9  # measured 0.95; plain 2*atan2 gives 0.86


def test_non_normalised_and_general_quaternions():
    from scipy.spatial.transform import Rotation
    for theta in (0.7, -0.7, 1.5, -1.5):
        x, y, z, w = c.pitch_to_quaternion(theta)
        for s in (3.0, 1e-3, -2.0):
            assert abs(c.quaternion_to_pitch(s * x, s * y, s * z, s * w) - theta) < 1e-14
    rng = np.random.default_rng(0)
    for _ in range(200):
        yaw, pitch, roll = rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)
        qx, qy, qz, qw = Rotation.from_euler('ZYX', [yaw, pitch, roll]).as_quat() * rng.uniform(0.1, 5)
        assert abs(c.quaternion_to_pitch(qx, qy, qz, qw) - pitch) < 1e-12
    with pytest.raises(BadInput):
        c.quaternion_to_pitch(0, 0, 0, 0)
    with pytest.raises(BadInput):
        c.quaternion_to_pitch(0, float('nan'), 0, 1)


# --- builders / parsers through CDR ------------------------------------------------------
T_CASES = [0, 10_000_000, 59_990_000_000, 123_456_789_012]


@pytest.mark.parametrize('theta', EDGE_PITCH[:12])
def test_measurement_roundtrip(theta):
    R = np.array([[2.5e-5, -1.25e-7], [-1.25e-7, 3.046e-6]])
    for t in T_CASES:
        y = np.array([4.987654321012345, theta])
        m = wire(c.measurement_msg(t, y, R))
        t2, y2 = c.measurement_to_y(m)
        assert t2 == t and same_bits(y2[0], y[0]) and same_bits(y2[1], c.pitch_as_transported(theta))
        assert same_bits(c.measurement_cov(m), R)
        cov = np.asarray(m.pose.covariance).reshape(6, 6)
        assert cov[2, 2] == R[0, 0] and cov[4, 4] == R[1, 1] and cov[2, 4] == cov[4, 2] == R[0, 1]
        for i in (0, 1, 3, 5):
            assert cov[i, i] == c.UNOBSERVED_VARIANCE
        assert m.header.frame_id == k.WORLD_FRAME
        q = m.pose.pose.orientation
        assert (q.x, q.z) == (0.0, 0.0) and bits(q.y) == bits(math.sin(theta / 2))


@pytest.mark.parametrize('theta', [-0.4, 1.4, -math.pi / 2 + 1e-9, math.pi / 2])
def test_odometry_roundtrip(theta):
    x = np.array([-0.0123456789, 0.3333333333333333, 5.000000000000001, theta])
    P = np.array([[1e-4, 2e-6, 0, 0], [2e-6, 3e-4, 0, 0], [0, 0, 1e-5, -1e-7], [0, 0, -1e-7, 4e-6]])
    for cov in (None, P):
        m = wire(c.odometry_msg(59_990_000_000, x, cov))
        t2, x2 = c.odometry_to_x(m)
        assert t2 == 59_990_000_000
        assert same_bits(x2[:3], x[:3]) and same_bits(x2[3], c.pitch_as_transported(theta))
        assert m.twist.twist.linear.z == x[0] and m.twist.twist.angular.y == x[1]
        assert m.pose.pose.position.z == x[2]
        assert m.header.frame_id == k.WORLD_FRAME and m.child_frame_id == k.BODY_FRAME
        if cov is None:
            assert not np.any(np.asarray(m.pose.covariance)) and not np.any(np.asarray(m.twist.covariance))
        else:
            assert same_bits(c.odometry_cov(m), P)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=4, max_size=4),
       st.integers(min_value=0, max_value=2**31 * 10**9 - 1))
def test_odometry_property(xs, t):
    xs[3] = math.atan(xs[3])  # any pitch in (-pi/2, pi/2)
    m = wire(c.odometry_msg(t, xs))
    t2, x2 = c.odometry_to_x(m)
    assert t2 == t and same_bits(x2[:3], xs[:3]) and same_bits(x2[3], c.pitch_as_transported(xs[3]))


def test_elevator_roundtrip_and_errors():
    for d in (0.0, -0.5235987755982988, 1e-17, 0.087266462599716):
        t2, d2 = c.elevator_to_delta(wire(c.elevator_msg(123_450_000, d)))
        assert t2 == 123_450_000 and bits(d2) == bits(d)
    from sensor_msgs.msg import JointState
    js = JointState(name=['rudder', 'elevator'], position=[0.1, -0.2])
    assert c.elevator_to_delta(js)[1] == -0.2
    with pytest.raises(BadInput, match='elevator'):
        c.elevator_to_delta(JointState(name=['rudder'], position=[0.1]))
    with pytest.raises(BadInput):
        c.elevator_to_delta(JointState(name=['elevator'], position=[]))


def test_wave_clock_reference_roundtrip():
    t, w = c.wave_wrench_to_w(wire(c.wave_wrench_msg(10_000_000, -12.345678901234567, 0.1 + 0.2)))
    assert t == 10_000_000 and same_bits(w, [-12.345678901234567, 0.1 + 0.2])
    m = wire(c.wave_wrench_msg(0, 1.0, 2.0))
    assert m.header.frame_id == k.BODY_FRAME and m.wrench.force.z == 1.0 and m.wrench.torque.y == 2.0
    for t in T_CASES:
        assert c.clock_to_ns(wire(c.clock_msg(t))) == t
    for zr, tr in ((5.0, 0.0), (12.75, -0.17453292519943295), (0.0, math.pi / 2)):
        t2, r = c.reference_to_r(wire(c.reference_msg(2_000_000_000, zr, tr)))
        assert t2 == 2_000_000_000 and bits(r[0]) == bits(zr)
        assert bits(r[1]) == bits(c.pitch_as_transported(tr))


def test_diagnostics_roundtrip_exact():
    vals = {'solve_time_us': 123.456789012345678, 'third': 1 / 3, 'tiny': 5e-324,
            'np': np.float64(0.1) + np.float64(0.2), 'iterations': 17, 'np_int': np.int64(-4),
            'converged': True, 'flag': np.bool_(False), 'fault': 'none', 'empty': '',
            'nan': float('nan'), 'inf': float('-inf'), 'active': [0, 3, 5], 'du': np.array([0.1, -2.5e-3])}
    m = wire(c.diagnostics_msg(99_000_000, 'mpc', c.WARN, 'slow solve', vals))
    d = c.diagnostics_to_dict(m)
    assert d['t_ns'] == 99_000_000 and d['name'] == 'mpc' and d['level'] == c.WARN
    assert d['message'] == 'slow solve' and d['hardware_id'] == 'auv_dive'
    v = d['values']
    for key in ('solve_time_us', 'third', 'tiny', 'np'):
        assert bits(v[key]) == bits(vals[key])
    assert v['iterations'] == 17 and v['np_int'] == -4 and v['converged'] is True and v['flag'] is False
    assert v['fault'] == 'none' and v['empty'] == '' and math.isnan(v['nan']) and v['inf'] == -math.inf
    assert v['active'] == [0, 3, 5] and same_bits(v['du'], [0.1, -2.5e-3])
    with pytest.raises(BadInput):
        c.diagnostics_msg(0, 'x', 7, '', {})


def test_builder_input_validation():
    with pytest.raises(BadInput):
        c.measurement_msg(0, [1.0, 2.0, 3.0])
    with pytest.raises(BadInput):
        c.odometry_msg(0, [1.0, 2.0, 3.0, 4.0], np.eye(3))
    with pytest.raises(BadInput):
        c.measurement_msg(0, [1.0, 0.0], np.eye(3))
