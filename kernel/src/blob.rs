//! The versioned weight blob: parsed in place and validated once (see `docs/formats.md`).
