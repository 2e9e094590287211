//! Host cameras (OpenCV world->camera, K) and the one conversion from the WHU camera convention.
