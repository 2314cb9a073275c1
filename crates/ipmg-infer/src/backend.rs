//! The model interface the generation loop runs on, implemented by ONNX Runtime
//! ([`crate::ort_backend`]) and, with the cargo feature `tch`, by libtorch over the
//! TorchScript files (`crate::tch_backend`).

use crate::error::Result;

/// A row-major f32 array with its shape.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrF {
    /// Shape.
    pub shape: Vec<usize>,
    /// Values, row-major.
    pub data: Vec<f32>,
}

/// A row-major i64 array with its shape.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrI {
    /// Shape.
    pub shape: Vec<usize>,
    /// Values, row-major.
    pub data: Vec<i64>,
}

/// Last-position logits of both heads.
#[derive(Debug, Clone, PartialEq)]
pub struct Logits {
    /// Translation head (B, sizes.transl).
    pub transl: ArrF,
    /// Pet head (B, sizes.pet).
    pub pet: ArrF,
}

/// The models of a bundle.
pub trait Backend {
    /// KV cache plus the audio cross keys/values, kept in the backend's own memory.
    type Cache;
    /// Projected audio memory.
    type Memory;

    /// Runs an encoder (`body_encoder`, `hand_encoder`: rotations, positions;
    /// `transl_encoder`, `pet_encoder`: one input) -> codes (B, N).
    fn encode(&mut self, name: &str, inputs: &[&ArrF]) -> Result<ArrI>;
    /// Runs a decoder (`transl_decoder` -> (B,T,2), `pet_decoder` -> (B,T,20,3)).
    fn decode(&mut self, name: &str, codes: &ArrI) -> Result<ArrF>;
    /// `audio_proj`: log-mel (B, M, n_mels) -> memory.
    fn audio(&mut self, mel: &ArrF) -> Result<Self::Memory>;
    /// `gpt_prefix` on tokens (B, S) (empty past, modality-aware mask inside the graph).
    fn prefix(
        &mut self,
        tokens: &ArrI,
        memory: Option<&Self::Memory>,
    ) -> Result<(Logits, Self::Cache)>;
    /// `gpt_step` on tokens (B, 1) with the cache.
    fn step(&mut self, tokens: &ArrI, cache: &Self::Cache) -> Result<(Logits, Self::Cache)>;
}
