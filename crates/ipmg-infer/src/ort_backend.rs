//! [`Backend`] on ONNX Runtime through `ort` (the library is loaded dynamically, see
//! [`crate::runtime`]). The KV cache and the audio cross keys/values stay ONNX Runtime values
//! between steps (no copies back to the host).

use crate::backend::{ArrF, ArrI, Backend, Logits};
use crate::error::{GenError, Result};
use crate::manifest::{Manifest, ModelSpec};
use ort::session::{Session, SessionInputValue};
use ort::value::{DynValue, Tensor, TensorElementType};
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// Session options.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OrtOptions {
    /// Intra-op threads per session (0 = ONNX Runtime's default: all cores).
    pub threads: usize,
    /// Register the CUDA execution provider (an error when the runtime has none).
    pub cuda: bool,
}

/// The bundle's ONNX sessions.
pub struct OrtBackend {
    sessions: BTreeMap<String, Session>,
}

impl std::fmt::Debug for OrtBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OrtBackend")
            .field("models", &self.sessions.keys().collect::<Vec<_>>())
            .finish()
    }
}

/// KV cache + cross keys/values.
#[derive(Debug)]
pub struct OrtCache {
    k: DynValue,
    v: DynValue,
    cross: Option<Arc<(DynValue, DynValue)>>,
}

fn elem(dtype: &str) -> Option<TensorElementType> {
    match dtype {
        "float32" => Some(TensorElementType::Float32),
        "int64" => Some(TensorElementType::Int64),
        _ => None,
    }
}

/// Checks the ONNX signature against the manifest entry: names, element types, ranks and
/// every fixed size the manifest states.
fn check_signature(path: &Path, name: &str, s: &Session, spec: &ModelSpec) -> Result<()> {
    let sides = [
        ("input", s.inputs(), &spec.inputs),
        ("output", s.outputs(), &spec.outputs),
    ];
    for (side, got, want) in sides {
        let got_names: Vec<&str> = got.iter().map(|o| o.name()).collect();
        let want_names: Vec<&str> = want.iter().map(|o| o.name.as_str()).collect();
        if got_names != want_names {
            return Err(GenError::bundle(
                path,
                format!("ONNX {side}s {got_names:?} do not match the manifest's models.{name} {want_names:?}; the manifest does not belong to this file, re-export the bundle"),
            ));
        }
        for (o, w) in got.iter().zip(want.iter()) {
            let (Some(ty), Some(shape)) = (o.dtype().tensor_type(), o.dtype().tensor_shape())
            else {
                return Err(GenError::bundle(
                    path,
                    format!("{side} `{}` is not a tensor", w.name),
                ));
            };
            let dims: Vec<i64> = shape.iter().copied().collect();
            let fixed_ok = dims.len() == w.shape.len()
                && dims.iter().zip(&w.shape).all(|(d, ws)| match ws.as_i64() {
                    Some(n) => *d < 0 || *d == n,
                    None => true,
                });
            if elem(&w.dtype) != Some(ty) || !fixed_ok {
                return Err(GenError::bundle(
                    path,
                    format!(
                        "{side} `{}` is {ty:?} {dims:?} in the ONNX file but {} {:?} in the manifest; re-export the bundle",
                        w.name, w.dtype, w.shape
                    ),
                ));
            }
        }
    }
    Ok(())
}

impl OrtBackend {
    /// Opens the models the loop needs (and the context encoders when present) and checks
    /// their signatures against the manifest.
    pub fn open(bundle: &Path, man: &Manifest, opts: OrtOptions) -> Result<OrtBackend> {
        let env = crate::runtime::environment()?;
        let mut names: Vec<&str> = man.required_models();
        if man.has_context_encoders() {
            names.extend(["pet_encoder", "transl_encoder"]);
        }
        let mut sessions = BTreeMap::new();
        for name in names {
            let path = man.onnx_path(bundle, name);
            let spec = man.models.get(name).ok_or_else(|| {
                GenError::bundle(
                    bundle.join("manifest.json"),
                    format!("models.{name} is missing"),
                )
            })?;
            let bytes = std::fs::read(&path).map_err(|e| {
                GenError::bundle(
                    &path,
                    format!("cannot read ({e}); the bundle is incomplete, re-export it"),
                )
            })?;
            // no spin-waiting of idle worker threads: on shared or oversubscribed cores it
            // costs far more than it saves
            let mut b = Session::builder(env)
                .map_err(|e| GenError::bundle(&path, e.to_string()))?
                .with_intra_op_spinning(false)
                .map_err(|e| GenError::bundle(&path, e.to_string()))?;
            if opts.threads > 0 {
                b = b
                    .with_intra_threads(opts.threads)
                    .map_err(|e| GenError::bundle(&path, e.to_string()))?
                    .with_inter_threads(1)
                    .map_err(|e| GenError::bundle(&path, e.to_string()))?;
            }
            if opts.cuda {
                b = b
                    .with_execution_providers([ort::ep::CUDA::default().build().error_on_failure()])
                    .map_err(|e| {
                        GenError::Runtime(format!(
                            "CUDA execution provider unavailable ({e}); this ONNX Runtime has no CUDA: install onnxruntime-gpu and point ORT_DYLIB_PATH at it, or drop --cuda"
                        ))
                    })?;
            }
            let s = b.commit_from_memory(&bytes).map_err(|e| {
                GenError::bundle(&path, format!("not a loadable ONNX model ({e}); the file is corrupt, re-export the bundle"))
            })?;
            check_signature(&path, name, &s, spec)?;
            sessions.insert(name.to_string(), s);
        }
        Ok(OrtBackend { sessions })
    }

    fn run(
        &mut self,
        name: &str,
        inputs: Vec<(&str, SessionInputValue<'_>)>,
    ) -> Result<BTreeMap<String, DynValue>> {
        let s = self
            .sessions
            .get_mut(name)
            .ok_or_else(|| GenError::infer(name, "model not in the bundle"))?;
        let inputs: Vec<(Cow<'_, str>, SessionInputValue<'_>)> = inputs
            .into_iter()
            .map(|(k, v)| (Cow::Owned(k.to_string()), v))
            .collect();
        let out = s.run(inputs).map_err(|e| GenError::infer(name, e))?;
        Ok(out.into_iter().map(|(k, v)| (k.to_string(), v)).collect())
    }
}

fn tf(a: &ArrF, name: &str) -> Result<DynValue> {
    Ok(Tensor::from_array((a.shape.clone(), a.data.clone()))
        .map_err(|e| GenError::infer(name, e))?
        .into_dyn())
}
fn ti(a: &ArrI, name: &str) -> Result<DynValue> {
    Ok(Tensor::from_array((a.shape.clone(), a.data.clone()))
        .map_err(|e| GenError::infer(name, e))?
        .into_dyn())
}

fn take(out: &mut BTreeMap<String, DynValue>, name: &str, key: &str) -> Result<DynValue> {
    out.remove(key)
        .ok_or_else(|| GenError::infer(name, format!("no `{key}` output")))
}

fn to_f(v: &DynValue, name: &str) -> Result<ArrF> {
    let (s, d) = v
        .try_extract_tensor::<f32>()
        .map_err(|e| GenError::infer(name, e))?;
    Ok(ArrF {
        shape: s.iter().map(|x| *x as usize).collect(),
        data: d.to_vec(),
    })
}

fn to_i(v: &DynValue, name: &str) -> Result<ArrI> {
    let (s, d) = v
        .try_extract_tensor::<i64>()
        .map_err(|e| GenError::infer(name, e))?;
    Ok(ArrI {
        shape: s.iter().map(|x| *x as usize).collect(),
        data: d.to_vec(),
    })
}

/// Last position of (B, S, V) logits -> (B, V).
fn last(v: &DynValue, name: &str) -> Result<ArrF> {
    let (s, d) = v
        .try_extract_tensor::<f32>()
        .map_err(|e| GenError::infer(name, e))?;
    let [b, sl, vv] = s.iter().map(|x| *x as usize).collect::<Vec<_>>()[..] else {
        return Err(GenError::infer(
            name,
            format!("logits of rank {}, expected (B, S, V)", s.len()),
        ));
    };
    let mut out = Vec::with_capacity(b * vv);
    for i in 0..b {
        let o = (i * sl + sl - 1) * vv;
        out.extend_from_slice(&d[o..o + vv]);
    }
    Ok(ArrF {
        shape: vec![b, vv],
        data: out,
    })
}

impl Backend for OrtBackend {
    type Cache = OrtCache;
    type Memory = DynValue;

    fn encode(&mut self, name: &str, inputs: &[&ArrF]) -> Result<ArrI> {
        let keys: &[&str] = match name {
            "body_encoder" | "hand_encoder" => &["rotations", "positions"],
            "transl_encoder" => &["transl"],
            _ => &["pet"],
        };
        if keys.len() != inputs.len() {
            return Err(GenError::infer(
                name,
                format!("{} inputs given, {} needed", inputs.len(), keys.len()),
            ));
        }
        let mut v = Vec::new();
        for (k, a) in keys.iter().zip(inputs) {
            v.push((*k, SessionInputValue::from(tf(a, name)?)));
        }
        let mut out = self.run(name, v)?;
        to_i(&take(&mut out, name, "codes")?, name)
    }

    fn decode(&mut self, name: &str, codes: &ArrI) -> Result<ArrF> {
        let key = if name == "transl_decoder" {
            "transl"
        } else {
            "pet"
        };
        let mut out = self.run(name, vec![("codes", ti(codes, name)?.into())])?;
        to_f(&take(&mut out, name, key)?, name)
    }

    fn audio(&mut self, mel: &ArrF) -> Result<DynValue> {
        let mut out = self.run(
            "audio_proj",
            vec![("features", tf(mel, "audio_proj")?.into())],
        )?;
        take(&mut out, "audio_proj", "audio_memory")
    }

    fn prefix(&mut self, tokens: &ArrI, memory: Option<&DynValue>) -> Result<(Logits, OrtCache)> {
        let n = "gpt_prefix";
        let mut inputs = vec![("tokens", SessionInputValue::from(ti(tokens, n)?))];
        if let Some(m) = memory {
            inputs.push(("audio_memory", SessionInputValue::from(m.view())));
        }
        let mut out = self.run(n, inputs)?;
        let logits = Logits {
            transl: last(&take(&mut out, n, "logits_transl")?, n)?,
            pet: last(&take(&mut out, n, "logits_pet")?, n)?,
        };
        let cross = if memory.is_some() {
            Some(Arc::new((
                take(&mut out, n, "cross_k")?,
                take(&mut out, n, "cross_v")?,
            )))
        } else {
            None
        };
        Ok((
            logits,
            OrtCache {
                k: take(&mut out, n, "present_k")?,
                v: take(&mut out, n, "present_v")?,
                cross,
            },
        ))
    }

    fn step(&mut self, tokens: &ArrI, cache: &OrtCache) -> Result<(Logits, OrtCache)> {
        let n = "gpt_step";
        let mut inputs = vec![
            ("tokens", SessionInputValue::from(ti(tokens, n)?)),
            ("past_k", SessionInputValue::from(cache.k.view())),
            ("past_v", SessionInputValue::from(cache.v.view())),
        ];
        if let Some(c) = &cache.cross {
            inputs.push(("cross_k", SessionInputValue::from(c.0.view())));
            inputs.push(("cross_v", SessionInputValue::from(c.1.view())));
        }
        let mut out = self.run(n, inputs)?;
        let logits = Logits {
            transl: last(&take(&mut out, n, "logits_transl")?, n)?,
            pet: last(&take(&mut out, n, "logits_pet")?, n)?,
        };
        Ok((
            logits,
            OrtCache {
                k: take(&mut out, n, "present_k")?,
                v: take(&mut out, n, "present_v")?,
                cross: cache.cross.clone(),
            },
        ))
    }
}
