"""Motion: kinematics conventions and forward kinematics (`kinematics`), BVH files (`bvh`), motion features (`features`), and the dance-figure HMMs that generate poses (`figure_models`)."""
