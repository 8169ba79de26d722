"""rclpy glue shared by the nodes: the parameter table, the message conversions, main()."""

# History depth of the per-tick output topics (state, odom, /clock, commands, metrics). The
# writers are transient local, so a reader that matches late (a recorder started after the
# nodes, or one whose discovery took a few seconds) is sent the last OUTPUT_DEPTH samples
# first, the late-joiner history rosbag2 records when every publisher of a topic offers it:
# 2000 samples are 20 s of a 100 Hz run (a recorder started up to 5 s late plus 3 s of
# discovery still gets the run from its first state) and about 2 s of lockstep. A reliable
# writer also keeps them for a reader that falls behind in a burst.
OUTPUT_DEPTH = 2000


def __getattr__(name):
    """
    Build ``OUTPUT_QOS`` on first use, so that importing the parameter table needs no rclpy.

    ``OUTPUT_QOS`` is the QoS of every per-tick output: reliable, transient local, keep last
    OUTPUT_DEPTH. Volatile subscribers (the default of ``ros2 topic echo`` and of the nodes)
    match it as well.
    """
    if name != 'OUTPUT_QOS':
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=OUTPUT_DEPTH,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    globals()['OUTPUT_QOS'] = qos
    return qos
