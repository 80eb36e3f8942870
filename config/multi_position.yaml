# The multi-position Kalman schedule: five 180 deg turns, the first at 40 s (an answer
# within 0.1 deg by 2 min), then one every 180 s (40, 220, 400, 580, 760 s) to stop the
# walk of the unknown azimuth drift: p95 0.04 deg at 15 min in the paper case instead of
# 0.11 deg with one turn (RESULTS.md, bench/bench_accuracy.py).  Give it after the
# platform's file; it changes only the schedule:
#
#   ros2 run gyrocompass_ros alignment --ros-args --params-file config/paper.yaml \
#       --params-file config/multi_position.yaml -p use_sim_time:=true
#   montecarlo -n 1000 --params-file config/multi_position.yaml
#
# `plan --accuracy-deg A` finds the fastest schedule for another accuracy or grade.
/**:
  ros__parameters:
    method: kalman_two_position
    index_time_s: 40.0
    index_count: 5
    index_period_s: 180.0
