//! Cameras, projection, homographies and depth-to-normal.
