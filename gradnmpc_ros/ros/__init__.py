"""rclpy glue shared by the nodes: the parameter table, the message conversions, main()."""

# History depth of the per-tick output topics (state, odom, /clock, commands, metrics). A
# reliable writer keeps only its last `depth` samples for a reader that has not acknowledged
# them yet, so a recorder that falls behind in a burst (a lockstep run makes a dozen messages
# per step at about 1000 steps per second on two cores) loses whatever the writer dropped; 1000
# covers about a second of lockstep and ten seconds of a 100 Hz run.
OUTPUT_DEPTH = 1000
