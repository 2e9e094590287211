//! linear (to be written).
