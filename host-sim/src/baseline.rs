//! Baselines to measure the network against: the scaled mono prior and a classic plane sweep.
