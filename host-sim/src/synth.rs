//! Synthetic aerial scenes: terrain, buildings, trees, roads, water; true-geometry rendering; priors.
