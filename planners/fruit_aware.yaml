# Fruit-aware planning: every non-target fruit is an obstacle, fitted to its (completed) cloud as a
# PCA ellipsoid holding every point, inflated by `clearance`. Straight joint-space line first, RRTConnect when blocked.
name: fruit_aware
planner: RRTConnect
range: 0.0               # rad; 0 = OMPL default
time_budget: 1.0         # s per query (IK + planning + checks)
simplify_time: 0.05      # s
try_straight_line: true
via_samples: 24          # two-edge detours through random free configurations, before OMPL
motion_resolution: 0.002 # m: no robot point moves more than this between checked states
margin: 0.002            # m kept from every modelled obstacle
clearance: 0.005         # m inflation of fruit obstacles
obstacles: [static, stem, fruit]
obstacle_representation: ellipsoid
standoff: 0.07           # m pre-grasp distance along -approach (finger tips 15 mm past the TCP + 25 mm fruit radius + 30 mm)
lift_back: 0.04          # m detach pull along -approach
lift_up: 0.02            # m and upwards
retreat: 0.08            # m further back after the lift
cartesian_step: 0.005    # m between IK waypoints on straight Cartesian moves
pregrasp_opening: 0.010  # m: jaw opened to grasp width + this for the approach
approach_rolls: [0.35, -0.35, 0.7, -0.7]  # rad about the approach axis, tried when the given grasp is blocked
max_jaw_vertical: 0.5    # |jaw axis . z| limit for rolled grasps (theta_vert)
seed: 0
ik:
  restarts: 8
  max_iterations: 100
  damping: 0.001
  position_tolerance: 0.0001
  rotation_tolerance: 0.001
