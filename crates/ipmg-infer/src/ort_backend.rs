//! [`Backend`] on ONNX Runtime through `ort` (the library is loaded dynamically, see
//! [`crate::runtime`]). The KV cache and the audio cross keys/values stay ONNX Runtime values
//! between steps (no copies back to the host).

use crate::backend::{check_role, single_output, ArrF, ArrI, Backend, Logits};
use crate::error::{GenError, Result};
use crate::manifest::{Manifest, Model, ModelSpec, Role};
use crate::ort_cache;
use ort::session::builder::{GraphOptimizationLevel, SessionBuilder};
use ort::session::{Session, SessionInputValue};
use ort::value::{DynValue, Tensor, TensorElementType};
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Session options.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OrtOptions {
    /// Intra-op threads per session (0 = ONNX Runtime's default: all cores).
    pub threads: usize,
    /// Register the CUDA execution provider (an error when the runtime has none).
    pub cuda: bool,
    /// Rows of the GPT batch the caller will sample (samples, twice with guidance; 0 = 1):
    /// with the model's width it decides whether `gpt_step` splits its work over threads.
    pub step_rows: usize,
}

/// The bundle's ONNX sessions.
pub struct OrtBackend {
    sessions: BTreeMap<Model, Session>,
    /// Verified models opened on first use (the context encoders).
    lazy: Vec<Model>,
    bundle: PathBuf,
    man: Manifest,
    opts: OrtOptions,
    audio: bool,
}

impl std::fmt::Debug for OrtBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OrtBackend")
            .field(
                "models",
                &self.sessions.keys().map(|m| m.as_str()).collect::<Vec<_>>(),
            )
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
fn check_signature(path: &Path, name: Model, s: &Session, spec: &ModelSpec) -> Result<()> {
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

/// Multiply-adds of the per-token step's largest matrix product (rows x width x 4 width, the
/// MLP's first layer) below which `gpt_step` runs on one thread. Each of its operators is a
/// few rows (batch x 1 token) times a weight matrix, and handing half of one to a second
/// thread (woken without spinning: tens of microseconds) costs more than it saves until the
/// product takes a good fraction of a millisecond (~2^20 multiply-adds). Measured on 2 cores,
/// 10 s clip, guidance (2 rows): medium (width 128, 131 k) sampling 0.24 s on 2 threads ->
/// 0.19 s on one; paper size (width 512, 2.1 M) 1.18 s on 2 threads, 1.55 s on one.
pub const STEP_SPLIT_MACS: usize = 1 << 20;

/// Intra-op threads of model `m`'s session, `opts.threads` being the user's (0 = ONNX
/// Runtime's default, all cores): [`STEP_SPLIT_MACS`] decides for `gpt_step`; the per-window
/// models (prefix, encoders, decoders) see whole windows and keep every thread.
fn intra_threads(m: Model, opts: &OrtOptions, width: usize) -> usize {
    let macs = opts.step_rows.max(1) * width * 4 * width;
    match m {
        Model::GptStep if macs < STEP_SPLIT_MACS => 1,
        _ => opts.threads,
    }
}

/// How sessions are built: the runtime, threads, CUDA and the optimised-graph cache.
struct Opener<'a> {
    env: &'static ort::environment::Environment,
    opts: OrtOptions,
    cache: Option<PathBuf>,
    bundle: &'a Path,
    man: &'a Manifest,
}

impl<'a> Opener<'a> {
    fn new(bundle: &'a Path, man: &'a Manifest, opts: OrtOptions) -> Result<Opener<'a>> {
        let env = crate::runtime::environment()?;
        let cache = crate::runtime::locate_library()
            .ok()
            .and_then(|l| ort_cache::folder(&l));
        Ok(Opener {
            env,
            opts,
            cache,
            bundle,
            man,
        })
    }

    fn builder(&self, path: &Path, name: Model) -> Result<SessionBuilder> {
        let err = |e: ort::Error<SessionBuilder>| GenError::bundle(path, e.to_string());
        // no spin-waiting of idle worker threads: on shared or oversubscribed cores it
        // costs far more than it saves
        let mut b = Session::builder(self.env)
            .map_err(|e| GenError::bundle(path, e.to_string()))?
            .with_intra_op_spinning(false)
            .map_err(err)?;
        let threads = intra_threads(name, &self.opts, self.man.gpt.width);
        if threads > 0 {
            b = b
                .with_intra_threads(threads)
                .map_err(err)?
                .with_inter_threads(1)
                .map_err(err)?;
        }
        if self.opts.cuda {
            b = b
                .with_execution_providers([ort::ep::CUDA::default().build().error_on_failure()])
                .map_err(|e| {
                    GenError::Runtime(format!(
                        "CUDA execution provider unavailable ({e}); this ONNX Runtime has no CUDA: install onnxruntime-gpu and point ORT_DYLIB_PATH at it, or drop --cuda"
                    ))
                })?;
        }
        Ok(b)
    }

    /// The cached optimised graph, when it loads and still has the manifest's signature.
    fn load_cached(&self, entry: &Path, name: Model, spec: &ModelSpec) -> Option<Session> {
        let bytes = std::fs::read(entry).ok()?;
        let mut b = self
            .builder(entry, name)
            .ok()?
            .with_optimization_level(GraphOptimizationLevel::Disable)
            .ok()?;
        let s = b.commit_from_memory(&bytes).ok()?;
        check_signature(entry, name, &s, spec).ok()?;
        Some(s)
    }

    /// Optimises `bytes` and writes the optimised graph to `entry` (temp file, then rename).
    fn optimise_and_cache(
        &self,
        path: &Path,
        name: Model,
        bytes: &[u8],
        entry: &Path,
    ) -> Option<Session> {
        let dir = entry.parent()?;
        std::fs::create_dir_all(dir).ok()?;
        let tmp = ort_cache::temp_for(entry);
        let s = self
            .builder(path, name)
            .ok()?
            .with_optimization_level(GraphOptimizationLevel::All)
            .ok()?
            .with_optimized_model_path(&tmp)
            .ok()?
            .commit_from_memory(bytes);
        let ok = s.is_ok() && std::fs::rename(&tmp, entry).is_ok();
        if !ok {
            let _ = std::fs::remove_file(&tmp);
        }
        s.ok()
    }

    /// Opens one model: from the cache, else optimised (and cached), signature checked.
    fn open(&self, name: Model) -> Result<Session> {
        let path = self.man.onnx_path(self.bundle, name);
        let spec = self.man.model(name).ok_or_else(|| {
            GenError::bundle(
                self.bundle.join("manifest.json"),
                format!("models.{name} is missing"),
            )
        })?;
        let entry = match (&self.cache, self.opts.cuda) {
            (Some(dir), false) => path
                .file_name()
                .and_then(|f| self.man.files.get(f.to_string_lossy().as_ref()))
                .and_then(|sha| ort_cache::entry(dir, sha)),
            _ => None,
        };
        if let Some(e) = &entry {
            if let Some(s) = self.load_cached(e, name, spec) {
                return Ok(s);
            }
        }
        let bytes = std::fs::read(&path).map_err(|e| {
            GenError::bundle(
                &path,
                format!("cannot read ({e}); the bundle is incomplete, re-export it"),
            )
        })?;
        let cached = entry.and_then(|e| self.optimise_and_cache(&path, name, &bytes, &e));
        let s = match cached {
            Some(s) => s,
            None => self.builder(&path, name)?.commit_from_memory(&bytes).map_err(|e| {
                GenError::bundle(&path, format!("not a loadable ONNX model ({e}); the file is corrupt, re-export the bundle"))
            })?,
        };
        check_signature(&path, name, &s, spec)?;
        Ok(s)
    }
}

impl OrtBackend {
    /// Opens the models the loop needs, in parallel, and checks their signatures against the
    /// manifest; the context encoders (used from a second window on) are verified now and
    /// opened on first use. Optimised graphs are cached ([`ort_cache`]).
    pub fn open(bundle: &Path, man: &Manifest, opts: OrtOptions) -> Result<OrtBackend> {
        let files: Vec<String> = man
            .models_to_open()
            .into_iter()
            .filter_map(|m| {
                man.onnx_path(bundle, m)
                    .file_name()
                    .map(|f| f.to_string_lossy().into_owned())
            })
            .collect();
        crate::verify::verify_files(bundle, man, &files)?;
        let opener = Opener::new(bundle, man, opts)?;
        let eager = man.required_models();
        // building a session is mostly single-threaded graph work: one worker per core (at most
        // `--threads`), each taking the largest file not yet taken (longest-processing-time
        // order: the GPT graphs take several times the encoders' time)
        let par = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(if opts.threads > 0 {
                opts.threads
            } else {
                usize::MAX
            })
            .max(1);
        let mut queue = eager.clone();
        queue.sort_by_cached_key(|m| {
            std::cmp::Reverse(std::fs::metadata(man.onnx_path(bundle, *m)).map_or(0, |md| md.len()))
        });
        let next = std::sync::atomic::AtomicUsize::new(0);
        let mut opened: Vec<(Model, Result<Session>)> = std::thread::scope(|sc| {
            let workers: Vec<_> = (0..par.min(queue.len()))
                .map(|_| {
                    sc.spawn(|| {
                        let mut done = Vec::new();
                        while let Some(&m) =
                            queue.get(next.fetch_add(1, std::sync::atomic::Ordering::Relaxed))
                        {
                            done.push((m, opener.open(m)));
                        }
                        done
                    })
                })
                .collect();
            workers
                .into_iter()
                .map(|h| {
                    h.join()
                        .map_err(|_| GenError::infer("models", "opening a model panicked"))
                })
                .collect::<Result<Vec<_>>>()
        })?
        .into_iter()
        .flatten()
        .collect();
        // the first failure in the manifest's order, whichever worker met it first
        opened.sort_by_key(|(m, _)| eager.iter().position(|e| e == m));
        let mut sessions = BTreeMap::new();
        for (m, r) in opened {
            sessions.insert(m, r?);
        }
        let lazy = man
            .models_to_open()
            .into_iter()
            .filter(|m| !sessions.contains_key(m))
            .collect();
        Ok(OrtBackend {
            sessions,
            lazy,
            bundle: bundle.to_path_buf(),
            man: man.clone(),
            opts,
            audio: man.audio.enabled,
        })
    }

    /// The session of `m`, opened now if it is one of the lazily opened models.
    fn session(&mut self, m: Model) -> Result<&mut Session> {
        if !self.sessions.contains_key(&m) && self.lazy.contains(&m) {
            let s = Opener::new(&self.bundle, &self.man, self.opts)?.open(m)?;
            self.sessions.insert(m, s);
        }
        self.sessions
            .get_mut(&m)
            .ok_or_else(|| GenError::infer(m.as_str(), "model not in the bundle"))
    }

    /// Runs `m` on `inputs`, bound in order to the input names `m` has in a bundle with
    /// (`audio` true) or without audio.
    fn run(
        &mut self,
        m: Model,
        audio: bool,
        inputs: Vec<SessionInputValue<'_>>,
    ) -> Result<BTreeMap<String, DynValue>> {
        let name = m.as_str();
        let keys = m.inputs(audio);
        if keys.len() != inputs.len() {
            return Err(GenError::infer(
                name,
                format!("{} inputs given, {} needed", inputs.len(), keys.len()),
            ));
        }
        let s = self.session(m)?;
        let inputs: Vec<(Cow<'_, str>, SessionInputValue<'_>)> =
            keys.iter().map(|k| Cow::Borrowed(*k)).zip(inputs).collect();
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

    fn encode(&mut self, m: Model, inputs: &[&ArrF]) -> Result<ArrI> {
        check_role(m, Role::Encoder)?;
        let name = m.as_str();
        let v = inputs
            .iter()
            .map(|a| Ok(SessionInputValue::from(tf(a, name)?)))
            .collect::<Result<Vec<_>>>()?;
        let mut out = self.run(m, self.audio, v)?;
        to_i(&take(&mut out, name, single_output(m, self.audio)?)?, name)
    }

    fn decode(&mut self, m: Model, codes: &ArrI) -> Result<ArrF> {
        check_role(m, Role::Decoder)?;
        let name = m.as_str();
        let mut out = self.run(m, self.audio, vec![ti(codes, name)?.into()])?;
        to_f(&take(&mut out, name, single_output(m, self.audio)?)?, name)
    }

    fn audio(&mut self, mel: &ArrF) -> Result<DynValue> {
        let m = Model::AudioProj;
        let name = m.as_str();
        let mut out = self.run(m, self.audio, vec![tf(mel, name)?.into()])?;
        take(&mut out, name, single_output(m, self.audio)?)
    }

    fn prefix(&mut self, tokens: &ArrI, memory: Option<&DynValue>) -> Result<(Logits, OrtCache)> {
        let n = Model::GptPrefix.as_str();
        let mut inputs = vec![SessionInputValue::from(ti(tokens, n)?)];
        if let Some(m) = memory {
            inputs.push(SessionInputValue::from(m.view()));
        }
        let mut out = self.run(Model::GptPrefix, memory.is_some(), inputs)?;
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
        let n = Model::GptStep.as_str();
        let mut inputs = vec![
            SessionInputValue::from(ti(tokens, n)?),
            SessionInputValue::from(cache.k.view()),
            SessionInputValue::from(cache.v.view()),
        ];
        if let Some(c) = &cache.cross {
            inputs.push(SessionInputValue::from(c.0.view()));
            inputs.push(SessionInputValue::from(c.1.view()));
        }
        let mut out = self.run(Model::GptStep, cache.cross.is_some(), inputs)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(threads: usize, step_rows: usize) -> OrtOptions {
        OrtOptions {
            threads,
            cuda: false,
            step_rows,
        }
    }

    #[test]
    fn step_threads_follow_the_work_per_operator() {
        // medium (width 128) with guidance: 2 x 128 x 512 = 131 k multiply-adds, one thread
        assert_eq!(intra_threads(Model::GptStep, &opts(2, 2), 128), 1);
        // four guided samples: 8 rows, 524 k, still one
        assert_eq!(intra_threads(Model::GptStep, &opts(2, 8), 128), 1);
        // 32 rows: 2.1 M, split as the user asked
        assert_eq!(intra_threads(Model::GptStep, &opts(2, 32), 128), 2);
        // paper size (width 512) with guidance: 2.1 M
        assert_eq!(intra_threads(Model::GptStep, &opts(2, 2), 512), 2);
        // 0 rows counts as 1; 0 threads (runtime default) passes through
        assert_eq!(intra_threads(Model::GptStep, &opts(0, 0), 512), 0);
        assert_eq!(intra_threads(Model::GptStep, &opts(0, 0), 128), 1);
        // the per-window models always get the user's threads
        for m in [Model::GptPrefix, Model::PetDecoder, Model::AudioProj] {
            assert_eq!(intra_threads(m, &opts(2, 2), 128), 2);
        }
    }
}
