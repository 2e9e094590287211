//! WHU / LuoJia dataset layout: reading and writing images, cameras, depth, priors, view lists.
