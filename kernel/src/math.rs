//! no_std elementary functions with measured accuracy (see `docs/numerics.md`).
