"""The ROS adapter layer every OMPR node shares (docs/architecture.md, "Three layers").

Between the pure cores (`<package>/core`: numpy, no rclpy) and the nodes
(`<package>/nodes`): what turns a core into a ROS 2 node and its data into messages.

    qos               the QoS profiles of the graph's topics
    node_runner       unknown-parameter check, the executor, main() of every node (run_node)
    parameter_table   one parameter table per node: names, defaults, descriptors, ranges
    startup           signals from a node's first moment (SIGINT 0, SIGTERM 143)
    wire              CDR images and readers of the per-step messages (the hot path)
    writer_guard      raw subscriptions that know each message's writer (one writer per topic)
    conversions       ompr_msgs <-> the cores' TaskSamples / JointSamples
"""
