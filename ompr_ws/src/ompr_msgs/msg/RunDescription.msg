# Description of one experiment run, stored in every bag (latched).

std_msgs/Header header           # stamp: 0, the sim time of the run's start (docs/bags.md, "Time base")
string run_id                    # unique name of the run, e.g. "arc_ff_ccc_20261213T101500"
string strategy                  # control strategy: "pid", "ccc", "ff_ccc", ...
string path                      # path preset or "csv:<file>"
string mode                      # "lockstep" or "realtime"
uint32 seed                      # seed of every random generator of the run
float64 control_rate             # Hz, plant/controller exchange rate
string robot_file                # robot description YAML used (path)
string robot_yaml                # its full text
string gains_yaml                # controller gains as YAML text
string parameters_yaml           # every parameter of every node of the run as YAML text
string versions_yaml             # versions as YAML text: project, git commit, python, rclpy, numpy, scipy
