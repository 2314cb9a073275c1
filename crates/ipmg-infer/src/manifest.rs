//! `manifest.json` of a model bundle written by `ipmg export` (docs/FORMATS.md, "Model
//! bundle (`ipmg export`)"): token layout, canonical frame, audio front end, GPT shape and
//! every model's inputs/outputs with dtypes and symbolic shapes.

use crate::error::{GenError, Result};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The bundle format this build reads.
pub const FORMAT: &str = "ipmg-bundle";
/// The manifest version this build reads.
pub const VERSION: u32 = 1;
/// The tokenizer feature layout this build reads (`features_version`; absent = 1): 2 =
/// pelvis-relative body positions + root trajectory and wrist-relative hands, computed inside
/// the encoder graphs from the canonical window inputs (`crate::features`).
pub const FEATURES_VERSION: u32 = 2;

/// The manifest (fields `ipet generate` uses; others are ignored).
#[derive(Debug, Clone, Deserialize)]
pub struct Manifest {
    /// Must be [`FORMAT`].
    pub format: String,
    /// Must be [`VERSION`].
    pub version: u32,
    /// Must be [`FEATURES_VERSION`] (absent in bundles written before it existed: 1).
    #[serde(default = "features_v1")]
    pub features_version: u32,
    /// Config name (`small`, `paper`, ...).
    #[serde(default)]
    pub name: String,
    /// Model frame rate (frames/s); inputs are resampled to it.
    pub fps: f64,
    /// Frames per window (the paper: 300).
    pub window: usize,
    /// Frames per token.
    pub downsampling: usize,
    /// Tokens per stream and window.
    pub tokens_per_stream: usize,
    /// Token layout.
    pub tokens: Tokens,
    /// GPT shape.
    pub gpt: GptSpec,
    /// Audio front end.
    pub audio: AudioSpec,
    /// Models by name.
    pub models: BTreeMap<String, ModelSpec>,
    /// How the generated dog is put together (absent in older bundles: the defaults).
    #[serde(default)]
    pub dog: DogSpec,
    /// Default sampling parameters.
    #[serde(default)]
    pub sampling: Option<Sampling>,
    /// The training run's `metrics.json` (only the parts `ipet generate` reports).
    #[serde(default)]
    pub metrics: Option<RunMetrics>,
    /// SHA-256 (hex) of every file of the bundle by file name; checked when a backend opens a
    /// model ([`crate::verify`]).
    #[serde(default)]
    pub files: BTreeMap<String, String>,
}

/// What a bundle's training run measured (`metrics` in the manifest).
#[derive(Debug, Clone, Default, Deserialize)]
pub struct RunMetrics {
    /// Command following on the run's val sessions (`ipmg eval reaction`).
    #[serde(default)]
    pub reaction: Option<ReactionMetrics>,
}

/// Reaction to commands: fidelity 1 = the generated dog carries out commands as often as the
/// ground-truth dog beyond its base rate, 0 = no more than at random moments.
#[derive(Debug, Clone, Default, Deserialize)]
pub struct ReactionMetrics {
    /// Fidelity, mean over samples.
    pub fidelity: Option<f64>,
    /// 95 % CI half-width over samples.
    #[serde(default)]
    pub fidelity_ci95: Option<f64>,
    /// Scored command events.
    #[serde(default)]
    pub events: Option<usize>,
    /// Why it was not measured.
    #[serde(default)]
    pub skipped: Option<String>,
}

impl Manifest {
    /// One line on the bundle's recorded command following, for the generate summary.
    pub fn reaction_line(&self) -> String {
        let name = if self.name.is_empty() {
            "bundle"
        } else {
            &self.name
        };
        match self.metrics.as_ref().and_then(|m| m.reaction.as_ref()) {
            Some(ReactionMetrics { fidelity: Some(f), fidelity_ci95, events, .. }) => format!(
                "model {name}: reaction fidelity {f:.2} ± {:.2} on its val sessions ({} command events; 1 = obeys like the real dog, 0 = ignores commands)",
                fidelity_ci95.unwrap_or(0.0),
                events.unwrap_or(0)
            ),
            Some(ReactionMetrics { skipped: Some(why), .. }) => format!("model {name}: reaction fidelity not measured ({why})"),
            _ => format!("model {name}: reaction fidelity not recorded (exported before `ipmg eval reaction`; retrain or see its MODEL_CARD.md)"),
        }
    }
}

/// Per-modality vocabulary offsets or sizes.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
pub struct PerKind {
    /// Hand tokens (both hands share a codebook).
    pub hand: usize,
    /// Body tokens.
    pub body: usize,
    /// Pet-human translation tokens.
    pub transl: usize,
    /// Pet (PetVAE) tokens.
    pub pet: usize,
}

/// Token layout: prefix streams, BOS, then the generated tokens: `transl_t` followed by
/// `pet_per_transl` pet tokens, for every translation token t (layout 375: `transl_t, pet_t`;
/// layout 525: `transl_t, pet_2t, pet_2t+1`).
#[derive(Debug, Clone, Deserialize)]
pub struct Tokens {
    /// Prefix streams in order (`hand_left`, `hand_right`, `body`, or `hands` = both hands in
    /// one stream in the 525-token layout; ablations use fewer).
    pub prefix_streams: Vec<String>,
    /// Tokens per window of each stream (absent in 375-layout bundles written before it:
    /// every stream has `tokens_per_stream`).
    #[serde(default)]
    pub stream_tokens: BTreeMap<String, usize>,
    /// Pet tokens after each translation token (absent = 1).
    #[serde(default = "one")]
    pub pet_per_transl: usize,
    /// Prefix length (tokens before BOS), bidirectional.
    pub prefix_len: usize,
    /// Full sequence length.
    pub seq_len: usize,
    /// Offsets of each vocabulary in the joint vocabulary.
    pub offsets: PerKind,
    /// Codebook sizes.
    pub sizes: PerKind,
    /// The BOS token id.
    pub bos: i64,
    /// Joint vocabulary size.
    pub vocab: usize,
}

/// GPT dimensions.
#[derive(Debug, Clone, Deserialize)]
pub struct GptSpec {
    /// Blocks.
    pub layers: usize,
    /// Heads.
    pub heads: usize,
    /// Width per head.
    pub head_dim: usize,
    /// Model width.
    pub width: usize,
    /// Positions.
    pub max_positions: usize,
}

/// Audio front end (log-mel, computed in Rust).
#[derive(Debug, Clone, Deserialize)]
pub struct AudioSpec {
    /// False for the no-audio ablation (no `audio_proj`, no cross-attention inputs).
    pub enabled: bool,
    /// Sample rate (Hz); inputs are resampled to it.
    pub sample_rate: u32,
    /// FFT size (samples).
    pub n_fft: usize,
    /// Hop (samples).
    pub hop: usize,
    /// Mel bands.
    pub n_mels: usize,
    /// Lowest band edge (Hz).
    pub fmin: f64,
    /// Highest band edge (Hz).
    pub fmax: f64,
    /// Log floor.
    #[serde(default = "floor")]
    pub log_floor: f64,
    /// Log-mel frames per window.
    pub frames_per_window: usize,
    /// Value of every log-mel entry when there is no audio (`ln(log_floor)`).
    #[serde(default = "silence")]
    pub silence_value: f64,
    /// `silence` (trained with audio dropout: absent audio is fed as silence) or `error`.
    #[serde(default = "missing")]
    pub missing_audio: String,
}

fn features_v1() -> u32 {
    1
}
fn one() -> usize {
    1
}
fn floor() -> f64 {
    1e-10
}
fn silence() -> f64 {
    1e-10f64.ln()
}
fn missing() -> String {
    "error".into()
}

/// `dog` of the manifest: what the translation decoder's output means.
#[derive(Debug, Clone, Copy, Default, Deserialize)]
pub struct DogSpec {
    /// `transl_frame`: `pelvis` (withers_xy - pelvis_xy, the default of older bundles) or
    /// `window` (withers_xy in the window's canonical frame).
    #[serde(default)]
    pub transl_frame: TranslFrame,
    /// `transl_along_heading`: the decoded withers step is projected onto the pose's heading
    /// and summed from the window's first frame ([`crate::features::along_heading`]); absent
    /// in bundles written before it (false).
    #[serde(default)]
    pub transl_along_heading: bool,
}

/// The frame of the translation tokens (`ipmg.config.TranslConfig`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TranslFrame {
    /// Relative to the human pelvis of the same frame.
    #[default]
    Pelvis,
    /// In the window's canonical frame (origin: the pelvis at the window's first frame).
    Window,
}

impl TranslFrame {
    /// The point the translation is relative to, on the floor of the canonical frame, for a
    /// frame whose pelvis is at `pelvis_xy`.
    pub fn reference(self, pelvis_xy: [f64; 2]) -> [f64; 3] {
        match self {
            TranslFrame::Pelvis => [pelvis_xy[0], pelvis_xy[1], 0.0],
            TranslFrame::Window => [0.0; 3],
        }
    }
}

/// Default sampling parameters of the bundle.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Sampling {
    /// Top-k.
    pub top_k: usize,
    /// Temperature.
    pub temperature: f32,
    /// Classifier-free guidance weight (1 = none; bundles before guidance lack it).
    #[serde(default = "unit_guidance")]
    pub guidance: f32,
}

fn unit_guidance() -> f32 {
    1.0
}

/// One input or output of a model.
#[derive(Debug, Clone, Deserialize)]
pub struct IoSpec {
    /// Name in the ONNX graph.
    pub name: String,
    /// `float32` or `int64`.
    pub dtype: String,
    /// Sizes (numbers) and symbolic names (strings).
    pub shape: Vec<serde_json::Value>,
}

/// One model of the bundle.
#[derive(Debug, Clone, Deserialize)]
pub struct ModelSpec {
    /// ONNX file name.
    pub onnx: String,
    /// TorchScript file name.
    #[serde(default)]
    pub torchscript: Option<String>,
    /// Inputs in call order.
    pub inputs: Vec<IoSpec>,
    /// Outputs.
    pub outputs: Vec<IoSpec>,
}

/// A model of the bundle: the typed contract between the manifest (`models.<name>`), the
/// files (`<name>.onnx`, `<name>.ts`) and the backends. Every name in a manifest must be one of
/// these ([`Manifest::read`] refuses others).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Model {
    /// Body tokenizer: canonical body rotations + positions -> codes.
    BodyEncoder,
    /// Hand tokenizer (one hand, or both in the 525 layout) -> codes.
    HandEncoder,
    /// Pet-human translation tokenizer (context re-encoding) -> codes.
    TranslEncoder,
    /// PetVAE encoder (context re-encoding) -> codes.
    PetEncoder,
    /// Translation codes -> pet-human translation (B, T, 2).
    TranslDecoder,
    /// Pet codes -> dog keypoints (B, T, 20, 3).
    PetDecoder,
    /// Log-mel -> audio memory (only in bundles with audio).
    AudioProj,
    /// GPT on the prefix + BOS: logits, KV cache (and the audio cross keys/values).
    GptPrefix,
    /// GPT on one token with the KV cache.
    GptStep,
}

/// What a model does in the generation loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Motion -> `codes`.
    Encoder,
    /// `codes` -> motion.
    Decoder,
    /// Log-mel -> audio memory.
    Audio,
    /// The autoregressive GPT.
    Gpt,
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Role::Encoder => "an encoder",
            Role::Decoder => "a decoder",
            Role::Audio => "the audio projection",
            Role::Gpt => "the GPT",
        })
    }
}

/// A model name this ipet does not know (see [`Model::parse`] for the bundle error).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown model `{0}` (this ipet knows {known})", known = Model::known())]
pub struct UnknownModel(pub String);

impl Model {
    /// Every model.
    pub const ALL: [Model; 9] = [
        Model::BodyEncoder,
        Model::HandEncoder,
        Model::TranslEncoder,
        Model::PetEncoder,
        Model::TranslDecoder,
        Model::PetDecoder,
        Model::AudioProj,
        Model::GptPrefix,
        Model::GptStep,
    ];

    /// The name in the manifest (`models.<name>`) and of the files `ipmg export` writes.
    pub const fn as_str(self) -> &'static str {
        match self {
            Model::BodyEncoder => "body_encoder",
            Model::HandEncoder => "hand_encoder",
            Model::TranslEncoder => "transl_encoder",
            Model::PetEncoder => "pet_encoder",
            Model::TranslDecoder => "transl_decoder",
            Model::PetDecoder => "pet_decoder",
            Model::AudioProj => "audio_proj",
            Model::GptPrefix => "gpt_prefix",
            Model::GptStep => "gpt_step",
        }
    }

    /// A manifest's model name; an unknown one is an error naming it and the manifest.
    pub fn parse(name: &str, manifest: &Path) -> Result<Model> {
        name.parse().map_err(|e: UnknownModel| {
            GenError::bundle(
                manifest,
                format!("models.{name}: {e}; the bundle was written by another `ipmg export`, re-export it with this one or update ipet"),
            )
        })
    }

    fn known() -> String {
        Model::ALL
            .iter()
            .map(|m| m.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// What the model does.
    pub const fn role(self) -> Role {
        match self {
            Model::BodyEncoder | Model::HandEncoder | Model::TranslEncoder | Model::PetEncoder => {
                Role::Encoder
            }
            Model::TranslDecoder | Model::PetDecoder => Role::Decoder,
            Model::AudioProj => Role::Audio,
            Model::GptPrefix | Model::GptStep => Role::Gpt,
        }
    }

    /// The inputs the loop binds, in call order (`audio`: the bundle has audio).
    pub const fn inputs(self, audio: bool) -> &'static [&'static str] {
        match (self, audio) {
            (Model::BodyEncoder | Model::HandEncoder, _) => &["rotations", "positions"],
            (Model::TranslEncoder, _) => &["transl"],
            (Model::PetEncoder, _) => &["pet"],
            (Model::TranslDecoder | Model::PetDecoder, _) => &["codes"],
            (Model::AudioProj, _) => &["features"],
            (Model::GptPrefix, true) => &["tokens", "audio_memory"],
            (Model::GptPrefix, false) => &["tokens"],
            (Model::GptStep, true) => &["tokens", "past_k", "past_v", "cross_k", "cross_v"],
            (Model::GptStep, false) => &["tokens", "past_k", "past_v"],
        }
    }

    /// The outputs the loop reads (the model may have more), the first one being what an
    /// encoder, decoder or `audio_proj` returns.
    pub const fn outputs(self, audio: bool) -> &'static [&'static str] {
        match (self, audio) {
            (
                Model::BodyEncoder | Model::HandEncoder | Model::TranslEncoder | Model::PetEncoder,
                _,
            ) => &["codes"],
            (Model::TranslDecoder, _) => &["transl"],
            (Model::PetDecoder, _) => &["pet"],
            (Model::AudioProj, _) => &["audio_memory"],
            (Model::GptPrefix, true) => &[
                "logits_transl",
                "logits_pet",
                "present_k",
                "present_v",
                "cross_k",
                "cross_v",
            ],
            (Model::GptPrefix, false) | (Model::GptStep, _) => {
                &["logits_transl", "logits_pet", "present_k", "present_v"]
            }
        }
    }

    /// True when every bundle like `man` must have the model (the context encoders are
    /// optional: without both, context is carried over as the previous codes).
    pub fn required(self, man: &Manifest) -> bool {
        match self {
            Model::BodyEncoder
            | Model::TranslDecoder
            | Model::PetDecoder
            | Model::GptPrefix
            | Model::GptStep => true,
            Model::HandEncoder => man
                .tokens
                .prefix_streams
                .iter()
                .any(|s| s.starts_with("hand")),
            Model::AudioProj => man.audio.enabled,
            Model::TranslEncoder | Model::PetEncoder => false,
        }
    }
}

impl std::str::FromStr for Model {
    type Err = UnknownModel;

    fn from_str(s: &str) -> std::result::Result<Model, UnknownModel> {
        Model::ALL
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| UnknownModel(s.to_string()))
    }
}

impl std::fmt::Display for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Manifest {
    /// Reads and validates `<bundle>/manifest.json`.
    pub fn read(bundle: &Path) -> Result<Manifest> {
        let path = bundle.join("manifest.json");
        let text = std::fs::read_to_string(&path).map_err(|e| {
            GenError::bundle(
                &path,
                format!(
                    "cannot read ({e}); --model must be a bundle folder written by `ipmg export`"
                ),
            )
        })?;
        // Bundles trained on precomputed audio features (e.g. MERT) carry no log-mel
        // parameters; say so before the missing fields would.
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) {
            if v["audio"]["features"].as_str() == Some("precomputed") {
                return Err(GenError::bundle(
                    &path,
                    "this bundle was trained on precomputed audio features (audio.features = \"precomputed\", e.g. MERT), which ipet generate cannot compute; sample it with python-train (`ipmg.onnx_sample.OnnxBundle`) or retrain with audio.features = \"logmel\"".to_string(),
                ));
            }
        }
        let m: Manifest = serde_json::from_str(&text).map_err(|e| {
            GenError::bundle(
                &path,
                format!("not a valid bundle manifest ({e}); re-export it with `ipmg export`"),
            )
        })?;
        m.validate(&path)?;
        Ok(m)
    }

    /// Models the loop needs.
    pub fn required_models(&self) -> Vec<Model> {
        Model::ALL
            .into_iter()
            .filter(|m| m.required(self))
            .collect()
    }

    /// Models a backend opens: the required ones and the context encoders when both are
    /// present.
    pub fn models_to_open(&self) -> Vec<Model> {
        let mut v = self.required_models();
        if self.has_context_encoders() {
            v.extend([Model::PetEncoder, Model::TranslEncoder]);
        }
        v
    }

    /// A model's manifest entry.
    pub fn model(&self, m: Model) -> Option<&ModelSpec> {
        self.models.get(m.as_str())
    }

    /// Tokens per window of a stream (`hand_left`, `hands`, `body`, `transl`, `pet`, ...).
    pub fn stream_len(&self, stream: &str) -> usize {
        self.tokens
            .stream_tokens
            .get(stream)
            .copied()
            .unwrap_or(self.tokens_per_stream)
    }

    /// Translation tokens per window.
    pub fn transl_tokens(&self) -> usize {
        self.stream_len("transl")
    }

    /// Pet tokens per window.
    pub fn pet_tokens(&self) -> usize {
        self.stream_len("pet")
    }

    /// Index in the generated sequence (0 = the token after BOS) of translation token `k`.
    pub fn transl_step(&self, k: usize) -> usize {
        k * (1 + self.tokens.pet_per_transl)
    }

    /// Index in the generated sequence of pet token `j`.
    pub fn pet_step(&self, j: usize) -> usize {
        let r = self.tokens.pet_per_transl;
        (j / r) * (1 + r) + 1 + j % r
    }

    /// True when generated token `i` (0 = after BOS) is a translation token.
    pub fn is_transl_step(&self, i: usize) -> bool {
        i.is_multiple_of(1 + self.tokens.pet_per_transl)
    }

    /// True when the bundle has the encoders needed to re-encode context across windows.
    pub fn has_context_encoders(&self) -> bool {
        self.model(Model::PetEncoder).is_some() && self.model(Model::TranslEncoder).is_some()
    }

    fn validate(&self, path: &Path) -> Result<()> {
        let bad = |msg: String| Err(GenError::bundle(path, msg));
        if self.format != FORMAT {
            return bad(format!(
                "format `{}` is not `{FORMAT}`; this is not an IPMG bundle",
                self.format
            ));
        }
        if self.version != VERSION {
            return bad(format!(
                "bundle version {} is not supported (this ipet reads version {VERSION}); re-export it with a matching `ipmg export` or update ipet",
                self.version
            ));
        }
        if self.features_version != FEATURES_VERSION {
            return bad(format!(
                "features_version {} is not supported (this ipet reads {FEATURES_VERSION}: pelvis-relative body + root, wrist-relative hands); retrain and re-export the bundle with this python-train (`make train-small` or `ipmg train` + `ipmg export`)",
                self.features_version
            ));
        }
        if let Some(sm) = &self.sampling {
            if !(sm.guidance.is_finite() && sm.guidance >= 0.0) {
                return bad(format!(
                    "sampling.guidance {} must be a number >= 0",
                    sm.guidance
                ));
            }
        }
        if !(self.fps > 0.0 && self.fps.is_finite()) || self.window == 0 || self.downsampling == 0 {
            return bad("fps, window and downsampling must be positive".into());
        }
        if self.window / self.downsampling != self.tokens_per_stream {
            return bad(format!(
                "window {} / downsampling {} is not tokens_per_stream {}",
                self.window, self.downsampling, self.tokens_per_stream
            ));
        }
        let t = &self.tokens;
        for s in &t.prefix_streams {
            if !matches!(s.as_str(), "hand_left" | "hand_right" | "hands" | "body") {
                return bad(format!("tokens.prefix_streams: unknown stream `{s}`"));
            }
        }
        let (n_t, n_p, r) = (self.transl_tokens(), self.pet_tokens(), t.pet_per_transl);
        if n_t == 0
            || n_p != self.tokens_per_stream
            || r == 0
            || n_t * r != n_p
            || !self.window.is_multiple_of(n_t)
            || !self.window.is_multiple_of(n_p)
        {
            return bad(format!(
                "tokens: {n_t} translation and {n_p} pet tokens per window with pet_per_transl {r} do not fit a window of {} frames with tokens_per_stream {}",
                self.window, self.tokens_per_stream
            ));
        }
        let prefix: usize = t.prefix_streams.iter().map(|s| self.stream_len(s)).sum();
        if t.prefix_streams.is_empty()
            || t.prefix_len != prefix
            || t.seq_len != t.prefix_len + 1 + n_t + n_p
        {
            return bad(format!(
                "tokens: prefix_len {} / seq_len {} do not fit the streams {:?} ({prefix} tokens) + BOS + {n_t} translation + {n_p} pet tokens",
                t.prefix_len, t.seq_len, t.prefix_streams
            ));
        }
        let (o, z) = (t.offsets, t.sizes);
        let top = [
            o.hand + z.hand,
            o.body + z.body,
            o.transl + z.transl,
            o.pet + z.pet,
        ];
        if top.iter().any(|x| *x as i64 > t.bos) || t.bos as usize >= t.vocab {
            return bad(format!(
                "tokens: offsets {o:?} + sizes {z:?} overlap BOS {} / vocab {}",
                t.bos, t.vocab
            ));
        }
        if self.gpt.max_positions < t.seq_len
            || self.gpt.layers == 0
            || self.gpt.heads == 0
            || self.gpt.head_dim == 0
        {
            return bad(format!(
                "gpt: {:?} cannot hold seq_len {}",
                self.gpt, t.seq_len
            ));
        }
        let a = &self.audio;
        if a.sample_rate == 0 || a.n_fft == 0 || a.hop == 0 || a.n_mels == 0 || a.fmax <= a.fmin {
            return bad(
                "audio: sample_rate, n_fft, hop, n_mels must be positive and fmax > fmin".into(),
            );
        }
        if !matches!(a.missing_audio.as_str(), "silence" | "error") {
            return bad(format!(
                "audio.missing_audio `{}` is neither `silence` nor `error`",
                a.missing_audio
            ));
        }
        let mut present = Vec::new();
        for (name, spec) in &self.models {
            present.push((Model::parse(name, path)?, spec));
        }
        for m in self.required_models() {
            if self.model(m).is_none() {
                return bad(format!(
                    "models.{m} is missing; re-export the bundle with `ipmg export`"
                ));
            }
        }
        for (m, spec) in present {
            self.check_interface(path, m, spec)?;
        }
        Ok(())
    }

    fn check_interface(&self, path: &Path, m: Model, spec: &ModelSpec) -> Result<()> {
        let (ins, outs) = (m.inputs(self.audio.enabled), m.outputs(self.audio.enabled));
        let got_in: Vec<&str> = spec.inputs.iter().map(|i| i.name.as_str()).collect();
        let got_out: Vec<&str> = spec.outputs.iter().map(|i| i.name.as_str()).collect();
        let outs_ok = outs.iter().all(|o| got_out.contains(o));
        if got_in != ins || !outs_ok {
            return Err(GenError::bundle(
                path,
                format!("models.{m}: inputs {got_in:?} outputs {got_out:?}; this ipet needs {ins:?} -> {outs:?}"),
            ));
        }
        Ok(())
    }

    /// Path of a model's ONNX file.
    pub fn onnx_path(&self, bundle: &Path, m: Model) -> PathBuf {
        bundle.join(
            self.model(m)
                .map_or_else(|| format!("{m}.onnx"), |s| s.onnx.clone()),
        )
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn small_manifest() -> serde_json::Value {
        let bundle = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/ipmg-small");
        let text = std::fs::read_to_string(bundle.join("manifest.json")).unwrap();
        serde_json::from_str(&text).unwrap()
    }

    #[test]
    fn every_model_round_trips_through_its_name() {
        let mut names = std::collections::BTreeSet::new();
        for m in Model::ALL {
            assert_eq!(m.as_str().parse::<Model>(), Ok(m));
            assert_eq!(Model::parse(m.as_str(), Path::new("m.json")).unwrap(), m);
            assert_eq!(m.to_string(), m.as_str());
            assert!(names.insert(m.as_str()), "{m} twice");
            assert!(!m.inputs(true).is_empty() && !m.outputs(false).is_empty());
        }
        let e = "pet".parse::<Model>().unwrap_err().to_string();
        assert!(
            e.starts_with("unknown model `pet` (this ipet knows body_encoder, "),
            "{e}"
        );
        // the exported bundle has exactly these models, each with the interface of its Model
        let m: Manifest = serde_json::from_value(small_manifest()).unwrap();
        let got: Vec<Model> = m
            .models
            .keys()
            .map(|k| Model::parse(k, Path::new("m.json")).unwrap())
            .collect();
        assert_eq!(got.len(), Model::ALL.len());
        assert_eq!(m.required_models().len(), 7);
        assert_eq!(m.models_to_open().len(), 9);
        for x in Model::ALL {
            m.check_interface(Path::new("m.json"), x, m.model(x).unwrap())
                .unwrap();
        }
    }

    #[test]
    fn an_unknown_model_in_the_manifest_is_an_error() {
        let mut m = small_manifest();
        let d = tempfile::tempdir().unwrap();
        let pet = m["models"]["pet_encoder"].clone();
        m["models"]["dog_encoder"] = pet;
        std::fs::write(
            d.path().join("manifest.json"),
            serde_json::to_string(&m).unwrap(),
        )
        .unwrap();
        let e = Manifest::read(d.path()).unwrap_err().to_string();
        assert!(
            e.contains("manifest.json: models.dog_encoder: unknown model `dog_encoder`")
                && e.contains("gpt_step")
                && !e.contains('\n'),
            "{e}"
        );
        // the same bundle without it reads, and a required model missing is named
        m["models"].as_object_mut().unwrap().remove("dog_encoder");
        m["models"].as_object_mut().unwrap().remove("gpt_step");
        std::fs::write(
            d.path().join("manifest.json"),
            serde_json::to_string(&m).unwrap(),
        )
        .unwrap();
        let e = Manifest::read(d.path()).unwrap_err().to_string();
        assert!(
            e.contains("manifest.json: models.gpt_step is missing"),
            "{e}"
        );
    }

    #[test]
    fn the_recorded_reaction_fidelity_is_reported() {
        let bundle = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/ipmg-small");
        let text = std::fs::read_to_string(bundle.join("manifest.json")).unwrap();
        let mut m: serde_json::Value = serde_json::from_str(&text).unwrap();
        m["metrics"]["reaction"] =
            serde_json::json!({"fidelity": 0.8123, "fidelity_ci95": 0.05, "events": 57});
        let man: Manifest = serde_json::from_value(m.clone()).unwrap();
        assert!(
            man.reaction_line()
                .contains("reaction fidelity 0.81 ± 0.05 on its val sessions (57 command events"),
            "{}",
            man.reaction_line()
        );
        m["metrics"]["reaction"] = serde_json::json!({"skipped": "no val command"});
        let man: Manifest = serde_json::from_value(m.clone()).unwrap();
        assert!(man
            .reaction_line()
            .ends_with("not measured (no val command)"));
        m["metrics"] = serde_json::json!({"seconds": 3.0});
        let man: Manifest = serde_json::from_value(m).unwrap();
        assert!(man.reaction_line().contains("not recorded"));
    }

    #[test]
    fn older_feature_layouts_are_refused_with_a_re_export_hint() {
        let bundle = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/ipmg-small");
        let text = std::fs::read_to_string(bundle.join("manifest.json")).unwrap();
        let mut m: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(m["features_version"], serde_json::json!(FEATURES_VERSION));
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("manifest.json");
        for old in [None, Some(1)] {
            match old {
                None => m.as_object_mut().unwrap().remove("features_version"),
                Some(v) => m
                    .as_object_mut()
                    .unwrap()
                    .insert("features_version".into(), serde_json::json!(v)),
            };
            std::fs::write(&path, serde_json::to_string(&m).unwrap()).unwrap();
            let e = Manifest::read(d.path()).unwrap_err().to_string();
            assert!(
                e.contains("manifest.json")
                    && e.contains("features_version 1 is not supported")
                    && e.contains("re-export")
                    && !e.contains('\n'),
                "{e}"
            );
        }
    }

    #[test]
    fn precomputed_audio_bundles_get_a_clear_error() {
        let bundle = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/ipmg-small");
        let text = std::fs::read_to_string(bundle.join("manifest.json")).unwrap();
        let mut m: serde_json::Value = serde_json::from_str(&text).unwrap();
        let a = m["audio"].as_object_mut().unwrap();
        a.insert("features".into(), serde_json::json!("precomputed"));
        a.remove("n_fft");
        let d = tempfile::tempdir().unwrap();
        std::fs::write(
            d.path().join("manifest.json"),
            serde_json::to_string(&m).unwrap(),
        )
        .unwrap();
        let e = Manifest::read(d.path()).unwrap_err().to_string();
        assert!(
            e.contains("manifest.json")
                && e.contains("precomputed audio features")
                && e.contains("logmel")
                && !e.contains('\n'),
            "{e}"
        );
    }
}
