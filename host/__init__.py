"""PC-side controller: trajectories, odometry, controllers, the 16 ms loop."""
