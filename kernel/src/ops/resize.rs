//! resize (to be written).
