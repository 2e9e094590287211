//! Weight tooling: writes kernel blobs from float tensors (f32 / f16 / int8).
