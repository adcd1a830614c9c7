"""Motion: kinematics conventions and forward kinematics (`kinematics`), BVH files (`bvh`),
motion features (`features`), the dance-figure HMMs that generate poses
(`figure_models`) and their bar-by-bar live pose stream (`pose_stream`).
"""
