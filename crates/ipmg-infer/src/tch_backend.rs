//! [`Backend`] on libtorch through `tch` (cargo feature `tch`): the TorchScript files of the
//! bundle (`<model>.ts`, traced and frozen by `ipmg export`), the same models as the ONNX
//! files. The KV cache and the audio cross keys/values stay libtorch tensors between steps.
//!
//! Before a module is loaded its forward signature is read out of the TorchScript archive
//! (`data.pkl` names the top-level class, `code/` holds its `def forward(...)`) and checked
//! against the manifest: input names in order and the number of outputs. Output dtypes and
//! ranks are checked at every call.

use crate::backend::{check_role, single_output, ArrF, ArrI, Backend, Logits};
use crate::error::{GenError, Result};
use crate::manifest::{Manifest, Model, ModelSpec, Role};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use tch::{CModule, Device, IValue, Kind, Tensor};

/// Options of the libtorch backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TchOptions {
    /// Intra-op threads of libtorch (0 = libtorch's default: all cores). Process-wide.
    pub threads: usize,
    /// Run on the first CUDA device (an error when libtorch sees none).
    pub cuda: bool,
}

/// One loaded TorchScript module with what the manifest says about it.
struct Module {
    path: PathBuf,
    module: CModule,
    spec: ModelSpec,
}

/// The bundle's TorchScript modules.
pub struct TchBackend {
    modules: BTreeMap<Model, Module>,
    device: Device,
    audio: bool,
}

impl std::fmt::Debug for TchBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TchBackend")
            .field(
                "models",
                &self.modules.keys().map(|m| m.as_str()).collect::<Vec<_>>(),
            )
            .field("device", &self.device)
            .finish()
    }
}

/// KV cache + cross keys/values (libtorch tensors on the backend's device).
#[derive(Debug)]
pub struct TchCache {
    k: Tensor,
    v: Tensor,
    cross: Option<Rc<(Tensor, Tensor)>>,
}

/// The forward signature of a TorchScript archive: input names (without `self`) and the
/// number of returned tensors.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TsSignature {
    /// Argument names of `forward`, in order.
    pub inputs: Vec<String>,
    /// Tensors returned (1 for `Tensor`, n for `Tuple[...]` of n).
    pub outputs: usize,
}

/// First line of a libtorch message (its C++ errors carry a multi-line backtrace).
fn first_line(e: impl std::fmt::Display) -> String {
    let s = e.to_string();
    let line = s
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .unwrap_or("unknown error");
    line.to_string()
}

/// Reads the forward signature out of a TorchScript archive (a zip: `<root>/data.pkl` pickles
/// the top-level object, whose class `module\nName` is defined in
/// `<root>/code/<module as path>.py`).
pub fn ts_signature(bytes: &[u8]) -> std::result::Result<TsSignature, String> {
    let mut z = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| format!("not a TorchScript archive ({e})"))?;
    let pkl_name = z
        .file_names()
        .find(|n| n.ends_with("/data.pkl") && n.matches('/').count() == 1)
        .map(str::to_string)
        .ok_or("not a TorchScript archive (no <name>/data.pkl)")?;
    let root = pkl_name.trim_end_matches("data.pkl").to_string();
    let read = |z: &mut zip::ZipArchive<std::io::Cursor<&[u8]>>, name: &str| {
        let mut f = z
            .by_name(name)
            .map_err(|e| format!("archive entry {name}: {e}"))?;
        let mut buf = Vec::new();
        f.read_to_end(&mut buf)
            .map_err(|e| format!("archive entry {name}: {e}"))?;
        Ok::<Vec<u8>, String>(buf)
    };
    let pkl = read(&mut z, &pkl_name)?;
    // pickle GLOBAL opcode: b'c' module '\n' name '\n'
    let key = b"c__torch__";
    let at = pkl
        .windows(key.len())
        .position(|w| w == key)
        .ok_or("data.pkl names no __torch__ class")?;
    let rest = &pkl[at + 1..];
    let mut parts = rest.splitn(3, |b| *b == b'\n');
    let module = parts
        .next()
        .and_then(|m| std::str::from_utf8(m).ok())
        .ok_or("data.pkl: bad class module")?;
    let class = parts
        .next()
        .and_then(|m| std::str::from_utf8(m).ok())
        .ok_or("data.pkl: bad class name")?;
    let code_name = format!("{root}code/{}.py", module.replace('.', "/"));
    let code = String::from_utf8(read(&mut z, &code_name)?)
        .map_err(|_| format!("{code_name} is not UTF-8"))?;
    let cls = code
        .find(&format!("class {class}("))
        .ok_or(format!("{code_name} does not define class {class}"))?;
    let body = &code[cls..];
    let body = match body[1..].find("\nclass ") {
        Some(e) => &body[..e + 1],
        None => body,
    };
    let def = body
        .find("def forward(")
        .ok_or(format!("class {class} has no forward"))?;
    let sig = &body[def + "def forward(".len()..];
    let close = sig
        .find(") ->")
        .ok_or(format!("forward of {class}: no return annotation"))?;
    let args = &sig[..close];
    let ret_end = sig[close..]
        .find(":\n")
        .map(|e| close + e)
        .ok_or(format!("forward of {class}: unterminated signature"))?;
    let ret = sig[close + ") ->".len()..ret_end].trim();
    let inputs: Vec<String> = args
        .split(',')
        .map(str::trim)
        .filter(|a| !a.is_empty())
        .skip(1) // self
        .map(|a| a.split(':').next().unwrap_or(a).trim().to_string())
        .collect();
    let outputs = match ret.strip_prefix("Tuple[") {
        Some(inner) => inner.split(',').filter(|t| !t.trim().is_empty()).count(),
        None if ret == "Tensor" => 1,
        None => return Err(format!("forward of {class} returns `{ret}`, not tensors")),
    };
    Ok(TsSignature { inputs, outputs })
}

fn check_signature(path: &Path, name: Model, sig: &TsSignature, spec: &ModelSpec) -> Result<()> {
    let want: Vec<&str> = spec.inputs.iter().map(|i| i.name.as_str()).collect();
    if sig.inputs != want {
        return Err(GenError::bundle(
            path,
            format!(
                "TorchScript inputs {:?} do not match the manifest's models.{name} {want:?}; the manifest does not belong to this file, re-export the bundle",
                sig.inputs
            ),
        ));
    }
    if sig.outputs != spec.outputs.len() {
        return Err(GenError::bundle(
            path,
            format!(
                "TorchScript forward returns {} tensor(s) but the manifest's models.{name} lists {} outputs; re-export the bundle",
                sig.outputs,
                spec.outputs.len()
            ),
        ));
    }
    Ok(())
}

impl TchBackend {
    /// Opens the TorchScript modules the loop needs (and the context encoders when present)
    /// on the CPU or the first CUDA device, after checking their signatures against the
    /// manifest.
    pub fn open(bundle: &Path, man: &Manifest, opts: TchOptions) -> Result<TchBackend> {
        let device = if opts.cuda {
            if !tch::Cuda::is_available() {
                return Err(GenError::Runtime(
                    "--cuda: libtorch sees no CUDA device (no GPU, no driver, or a CPU-only torch wheel); drop --cuda".into(),
                ));
            }
            Device::Cuda(0)
        } else {
            Device::Cpu
        };
        if opts.threads > 0 {
            tch::set_num_threads(i32::try_from(opts.threads).unwrap_or(i32::MAX));
        }
        let files: Vec<String> = man
            .models_to_open()
            .into_iter()
            .filter_map(|m| man.model(m).and_then(|s| s.torchscript.clone()))
            .collect();
        crate::verify::verify_files(bundle, man, &files)?;
        let mut modules = BTreeMap::new();
        for name in man.models_to_open() {
            let spec = man.model(name).ok_or_else(|| {
                GenError::bundle(
                    bundle.join("manifest.json"),
                    format!("models.{name} is missing"),
                )
            })?;
            let file = spec.torchscript.as_deref().ok_or_else(|| {
                GenError::bundle(
                    bundle.join("manifest.json"),
                    format!("models.{name} has no `torchscript` file; re-export the bundle with `ipmg export` (it writes TorchScript unless told not to) or use --backend ort"),
                )
            })?;
            let path = bundle.join(file);
            let bytes = std::fs::read(&path).map_err(|e| {
                GenError::bundle(
                    &path,
                    format!("cannot read ({e}); the bundle has no TorchScript file for {name}, re-export it with `ipmg export` or use --backend ort"),
                )
            })?;
            let sig = ts_signature(&bytes).map_err(|e| {
                GenError::bundle(
                    &path,
                    format!("{e}; the file is corrupt, re-export the bundle"),
                )
            })?;
            check_signature(&path, name, &sig, spec)?;
            let mut module = CModule::load_data_on_device(&mut bytes.as_slice(), device)
                .map_err(|e| {
                    GenError::bundle(
                        &path,
                        format!(
                            "not a loadable TorchScript module ({}); the file is corrupt, re-export the bundle",
                            first_line(e)
                        ),
                    )
                })?;
            module.set_eval();
            modules.insert(
                name,
                Module {
                    path,
                    module,
                    spec: spec.clone(),
                },
            );
        }
        Ok(TchBackend {
            modules,
            device,
            audio: man.audio.enabled,
        })
    }

    /// The device the modules run on.
    pub fn device(&self) -> Device {
        self.device
    }

    /// Runs `model` on `inputs`; returns its outputs by the manifest's output names.
    fn run(&self, model: Model, inputs: Vec<Tensor>) -> Result<BTreeMap<String, Tensor>> {
        let name = model.as_str();
        let m = self
            .modules
            .get(&model)
            .ok_or_else(|| GenError::infer(name, "model not in the bundle"))?;
        let _guard = tch::no_grad_guard();
        let args: Vec<IValue> = inputs.into_iter().map(IValue::Tensor).collect();
        let out = m
            .module
            .forward_is(&args)
            .map_err(|e| GenError::infer(name, first_line(e)))?;
        let tensors: Vec<Tensor> = match out {
            IValue::Tensor(t) => vec![t],
            IValue::Tuple(v) => v
                .into_iter()
                .map(|x| match x {
                    IValue::Tensor(t) => Ok(t),
                    _ => Err(GenError::infer(
                        name,
                        format!("{}: an output is not a tensor", m.path.display()),
                    )),
                })
                .collect::<Result<_>>()?,
            _ => {
                return Err(GenError::infer(
                    name,
                    format!("{}: forward returned no tensors", m.path.display()),
                ))
            }
        };
        if tensors.len() != m.spec.outputs.len() {
            return Err(GenError::infer(
                name,
                format!(
                    "{} outputs, the manifest lists {}",
                    tensors.len(),
                    m.spec.outputs.len()
                ),
            ));
        }
        let mut map = BTreeMap::new();
        for (t, o) in tensors.into_iter().zip(&m.spec.outputs) {
            let want = match o.dtype.as_str() {
                "int64" => Kind::Int64,
                _ => Kind::Float,
            };
            let kind = t.f_kind().map_err(|e| GenError::infer(name, e))?;
            if kind != want || t.dim() != o.shape.len() {
                return Err(GenError::infer(
                    name,
                    format!(
                        "output `{}` is {kind:?} of rank {} but {} of rank {} in the manifest; re-export the bundle",
                        o.name,
                        t.dim(),
                        o.dtype,
                        o.shape.len()
                    ),
                ));
            }
            map.insert(o.name.clone(), t);
        }
        Ok(map)
    }

    fn tensor_f(&self, a: &ArrF, name: &str) -> Result<Tensor> {
        let shape: Vec<i64> = a.shape.iter().map(|d| *d as i64).collect();
        Tensor::f_from_slice(&a.data)
            .and_then(|t| t.f_reshape(shape.as_slice()))
            .and_then(|t| t.f_to_device(self.device))
            .map_err(|e| GenError::infer(name, first_line(e)))
    }

    fn tensor_i(&self, a: &ArrI, name: &str) -> Result<Tensor> {
        let shape: Vec<i64> = a.shape.iter().map(|d| *d as i64).collect();
        Tensor::f_from_slice(&a.data)
            .and_then(|t| t.f_reshape(shape.as_slice()))
            .and_then(|t| t.f_to_device(self.device))
            .map_err(|e| GenError::infer(name, first_line(e)))
    }
}

fn take(out: &mut BTreeMap<String, Tensor>, name: &str, key: &str) -> Result<Tensor> {
    out.remove(key)
        .ok_or_else(|| GenError::infer(name, format!("no `{key}` output")))
}

/// Copies a tensor to the host as (shape, row-major values).
fn host<T: tch::kind::Element + Default + Clone>(
    t: &Tensor,
    name: &str,
) -> Result<(Vec<usize>, Vec<T>)> {
    let t = t
        .f_to_device(Device::Cpu)
        .and_then(|t| t.f_contiguous())
        .map_err(|e| GenError::infer(name, first_line(e)))?;
    let shape: Vec<usize> = t.size().iter().map(|d| *d as usize).collect();
    let n = t.numel();
    let mut data = vec![T::default(); n];
    t.f_copy_data(&mut data, n)
        .map_err(|e| GenError::infer(name, first_line(e)))?;
    Ok((shape, data))
}

fn to_f(t: &Tensor, name: &str) -> Result<ArrF> {
    let (shape, data) = host::<f32>(t, name)?;
    Ok(ArrF { shape, data })
}

fn to_i(t: &Tensor, name: &str) -> Result<ArrI> {
    let (shape, data) = host::<i64>(t, name)?;
    Ok(ArrI { shape, data })
}

/// Last position of (B, S, V) logits -> (B, V).
fn last(t: &Tensor, name: &str) -> Result<ArrF> {
    if t.dim() != 3 {
        return Err(GenError::infer(
            name,
            format!("logits of rank {}, expected (B, S, V)", t.dim()),
        ));
    }
    let l = t
        .f_select(1, -1)
        .map_err(|e| GenError::infer(name, first_line(e)))?;
    to_f(&l, name)
}

fn logits(out: &mut BTreeMap<String, Tensor>, n: &str) -> Result<Logits> {
    Ok(Logits {
        transl: last(&take(out, n, "logits_transl")?, n)?,
        pet: last(&take(out, n, "logits_pet")?, n)?,
    })
}

impl Backend for TchBackend {
    type Cache = TchCache;
    type Memory = Tensor;

    fn encode(&mut self, m: Model, inputs: &[&ArrF]) -> Result<ArrI> {
        check_role(m, Role::Encoder)?;
        let name = m.as_str();
        let need = m.inputs(self.audio).len();
        if need != inputs.len() {
            return Err(GenError::infer(
                name,
                format!("{} inputs given, {need} needed", inputs.len()),
            ));
        }
        let ts = inputs
            .iter()
            .map(|a| self.tensor_f(a, name))
            .collect::<Result<Vec<_>>>()?;
        let mut out = self.run(m, ts)?;
        to_i(&take(&mut out, name, single_output(m, self.audio)?)?, name)
    }

    fn decode(&mut self, m: Model, codes: &ArrI) -> Result<ArrF> {
        check_role(m, Role::Decoder)?;
        let name = m.as_str();
        let c = self.tensor_i(codes, name)?;
        let mut out = self.run(m, vec![c])?;
        to_f(&take(&mut out, name, single_output(m, self.audio)?)?, name)
    }

    fn audio(&mut self, mel: &ArrF) -> Result<Tensor> {
        let m = Model::AudioProj;
        let n = m.as_str();
        let f = self.tensor_f(mel, n)?;
        let mut out = self.run(m, vec![f])?;
        take(&mut out, n, single_output(m, self.audio)?)
    }

    fn prefix(&mut self, tokens: &ArrI, memory: Option<&Tensor>) -> Result<(Logits, TchCache)> {
        let n = Model::GptPrefix.as_str();
        let mut inputs = vec![self.tensor_i(tokens, n)?];
        if let Some(m) = memory {
            inputs.push(m.shallow_clone());
        }
        let mut out = self.run(Model::GptPrefix, inputs)?;
        let lg = logits(&mut out, n)?;
        let cross = if memory.is_some() {
            Some(Rc::new((
                take(&mut out, n, "cross_k")?,
                take(&mut out, n, "cross_v")?,
            )))
        } else {
            None
        };
        Ok((
            lg,
            TchCache {
                k: take(&mut out, n, "present_k")?,
                v: take(&mut out, n, "present_v")?,
                cross,
            },
        ))
    }

    fn step(&mut self, tokens: &ArrI, cache: &TchCache) -> Result<(Logits, TchCache)> {
        let n = Model::GptStep.as_str();
        let mut inputs = vec![
            self.tensor_i(tokens, n)?,
            cache.k.shallow_clone(),
            cache.v.shallow_clone(),
        ];
        if let Some(c) = &cache.cross {
            inputs.push(c.0.shallow_clone());
            inputs.push(c.1.shallow_clone());
        }
        let mut out = self.run(Model::GptStep, inputs)?;
        let lg = logits(&mut out, n)?;
        Ok((
            lg,
            TchCache {
                k: take(&mut out, n, "present_k")?,
                v: take(&mut out, n, "present_v")?,
                cross: cache.cross.clone(),
            },
        ))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn first_line_drops_the_backtrace() {
        assert_eq!(
            first_line("\n  PytorchStreamReader failed reading zip archive\nException raised from ...\nframe #0"),
            "PytorchStreamReader failed reading zip archive"
        );
    }

    #[test]
    fn signature_of_a_small_archive() {
        // the layout torch.jit.save writes, reduced to the two entries the parser reads
        let mut buf = std::io::Cursor::new(Vec::new());
        {
            let mut w = zip::ZipWriter::new(&mut buf);
            let o = zip::write::SimpleFileOptions::default();
            use std::io::Write;
            w.start_file("m/data.pkl", o).unwrap();
            w.write_all(b"\x80\x02c__torch__.pkg.___torch_mangle_3\nStep\nq\x00)\x81}(ubq\x01.")
                .unwrap();
            w.start_file("m/code/__torch__/pkg/___torch_mangle_3.py", o)
                .unwrap();
            w.write_all(
                b"class Other(Module):\n  def forward(self: X,\n    a: Tensor) -> Tensor:\n    return a\nclass Step(Module):\n  __parameters__ = []\n  def forward(self: __torch__.pkg.___torch_mangle_3.Step,\n    tokens: Tensor,\n    past_k: Tensor) -> Tuple[Tensor, Tensor, Tensor]:\n    _0 = 1\n",
            )
            .unwrap();
            w.finish().unwrap();
        }
        let s = ts_signature(buf.get_ref()).unwrap();
        assert_eq!(
            s,
            TsSignature {
                inputs: vec!["tokens".into(), "past_k".into()],
                outputs: 3
            }
        );
        assert!(ts_signature(b"not a zip at all")
            .unwrap_err()
            .starts_with("not a TorchScript archive"));
    }
}
