//! The model interface the generation loop runs on, implemented by ONNX Runtime
//! ([`crate::ort_backend`]) and, with the cargo feature `tch`, by libtorch over the
//! TorchScript files (`crate::tch_backend`).

use crate::error::{GenError, Result};
use crate::manifest::{Model, Role};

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

    /// Runs an encoder on its [`Model::inputs`] ([`Model::BodyEncoder`],
    /// [`Model::HandEncoder`]: rotations, positions; [`Model::TranslEncoder`],
    /// [`Model::PetEncoder`]: one input) -> codes (B, N); an error for any other model.
    fn encode(&mut self, model: Model, inputs: &[&ArrF]) -> Result<ArrI>;
    /// Runs a decoder ([`Model::TranslDecoder`] -> (B,T,2), [`Model::PetDecoder`] ->
    /// (B,T,20,3)); an error for any other model.
    fn decode(&mut self, model: Model, codes: &ArrI) -> Result<ArrF>;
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

/// An error unless `model` has `role` (a backend asked to encode with a decoder, ...).
pub(crate) fn check_role(model: Model, role: Role) -> Result<()> {
    if model.role() == role {
        Ok(())
    } else {
        Err(GenError::infer(
            model.as_str(),
            format!("is {}, not {role}", model.role()),
        ))
    }
}

/// The one output an encoder, decoder or `audio_proj` returns.
pub(crate) fn single_output(model: Model, audio: bool) -> Result<&'static str> {
    match model.outputs(audio) {
        [key] => Ok(key),
        keys => Err(GenError::infer(
            model.as_str(),
            format!("has the outputs {keys:?}, not one"),
        )),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn a_model_is_only_run_in_its_role() {
        check_role(Model::PetEncoder, Role::Encoder).unwrap();
        let e = check_role(Model::PetDecoder, Role::Encoder)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "pet_decoder: inference failed: is a decoder, not an encoder"
        );
        assert_eq!(single_output(Model::PetDecoder, true).unwrap(), "pet");
        assert!(single_output(Model::GptStep, true).is_err());
    }
}
