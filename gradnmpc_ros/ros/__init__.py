"""rclpy glue shared by the nodes: the parameter table, the message conversions, main()."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# History depth of the per-tick output topics (state, odom, /clock, metrics). The
# writers are transient local, so a reader that matches late (a recorder started after the
# nodes, or one whose discovery took a few seconds) is sent the last OUTPUT_DEPTH samples
# first, the late-joiner history rosbag2 records when every publisher of a topic offers it:
# 2000 samples are 20 s of a 100 Hz run (a recorder started up to 5 s late plus 3 s of
# discovery still gets the run from its first state) and about 2 s of lockstep. A reliable
# writer also keeps them for a reader that falls behind in a burst.
OUTPUT_DEPTH = 2000

#: QoS of every per-tick output: reliable, transient local, keep last OUTPUT_DEPTH. Volatile
#: subscribers (the default of ``ros2 topic echo`` and of the nodes) match it as well.
OUTPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=OUTPUT_DEPTH,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: QoS of the commands (``cmd``, ``cmd_vel``): reliable, volatile, keep last 10, the ROS
#: default for actuation. A transient-local history is wrong here: a plant that (re)joins late
#: (a simulator restarted, a driver started after the controller) made Fast DDS hold back the new
#: commands for seconds behind the hundreds of old ones (measured: the unicycle stood still 3 s
#: after state 0, 305 ticks to converge instead of 14), and old commands are never to be acted
#: on. A recorder gets the command history from the controller's ``~/command`` instead (the
#: same u each tick, transient local like the other outputs, ``OUTPUT_QOS``): one that matched
#: late, or after the controller acted because discovery told the controller of the plant
#: before it told it of the recorder, still has every command from the first.
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)

#: QoS of the predicted trajectories (``~/predicted_states``, ``~/predicted_path``): M+1 states a
#: tick, so a long transient-local history would hold hundreds of MB at M = 2000; reliable,
#: volatile, the last second at 100 Hz. The controller builds them only while someone reads.
PREDICTED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)

#: Where a recorder reports what it has stored of a lockstep loop (``std_msgs/Int64MultiArray``:
#: the last stored state's stamp [ns] and the commands stored), relative to its namespace; the
#: lockstep ``sim`` of the namespace holds each step until it is covered.
PROGRESS_TOPIC = 'recorder/stored'
PROGRESS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
