//! shuffle (to be written).
