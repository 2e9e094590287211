//! PLY point clouds from a depth map and its camera.
