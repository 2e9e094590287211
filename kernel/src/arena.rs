//! The caller's arena: one `&mut [u8]`, typed aligned sub-allocations, scoped release, plans.
