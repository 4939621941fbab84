"""Motion on numpy arrays: kinematics, rotations, resampling, time maps, placement, joints."""
