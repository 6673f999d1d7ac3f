//! Import of the authors' PyTorch weights: the `state_dict` of NEU-REAL/CAO-RONet's `CAO_RONet`
//! (`torch.save(net.state_dict())`, @ 6e02682) into a ronet [`CaoRonet`] built from
//! [`ModelConfig::authors_code`], which computes the same function (docs/authors-code.md).
//!
//! The file is read with burn-store's PyTorch reader; [`weight_map`] is the explicit map from
//! their tensor names to ronet's parameter paths, with the layout change of each: a 1×1
//! convolution `[out, in, 1(, 1)]` becomes a linear `[in, out]`, a depthwise `Conv1d` `[E, 1, K]`
//! the causal conv's `[K, E]`, the CAM's `[1, 1, 1, 515]` affine a vector. Two of them are
//! re-parametrisations, exact at inference: a `Conv1d` bias in front of a BatchNorm moves into
//! the running mean (`BN(Wx + b)` with mean μ is `BN(Wx)` with mean μ − b), and the code's `alph`,
//! which weighs the distance term of both CAM scales, becomes ronet's per-scale β = 1 − alph on
//! the feature term. Every shape is checked; a tensor the map needs and the file lacks, or one the
//! file has and neither the map nor [`is_unused`] knows, is an error that names it.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::store::ModuleSnapshot;
use burn::store::pytorch_reader::{DType as TorchDType, PytorchReader};

use crate::config::ModelConfig;
use crate::loss::{LossWeights, NamedLossWeights};
use crate::npy::Array;
use crate::ops::scan::transpose;
use crate::training::Trainee;

mod weight_map;
pub use weight_map::{is_unused, weight_map};

/// What can go wrong reading the authors' weights; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("{path}: not a readable PyTorch checkpoint: {message}")]
    Unreadable { path: PathBuf, message: String },
    #[error(
        "{path}: no tensor `{name}`, which the authors' CAO_RONet has (is this its state_dict? \
         it holds {count} tensors, the first `{first}`)"
    )]
    Missing {
        path: PathBuf,
        name: String,
        count: usize,
        first: String,
    },
    #[error(
        "{path}: tensor `{name}` is not part of the authors' CAO_RONet (a foreign state_dict?)"
    )]
    Unexpected { path: PathBuf, name: String },
    #[error("{path}: tensor `{name}` has shape {got:?}, expected {expected:?} ({why})")]
    Shape {
        path: PathBuf,
        name: String,
        got: Vec<usize>,
        expected: Vec<usize>,
        why: String,
    },
    #[error(
        "{path}: tensor `{name}` is {dtype:?}, expected a float tensor (float32, float64, float16 or bfloat16)"
    )]
    DType {
        path: PathBuf,
        name: String,
        dtype: TorchDType,
    },
    #[error("{path}: tensor `{name}` holds a non-finite value")]
    NonFinite { path: PathBuf, name: String },
    #[error("{path}: cannot read tensor `{name}`: {message}")]
    Read {
        path: PathBuf,
        name: String,
        message: String,
    },
    #[error("ronet's network has no parameter `{0}` (the import map is out of date)")]
    Internal(String),
}

/// How one ronet parameter is made from the authors' tensors.
#[derive(Debug, Clone, PartialEq)]
pub enum Rule {
    /// The same values and layout.
    Copy(String),
    /// A 1×1 convolution or `nn.Linear` weight `[out, in]` with this many kernel axes of size 1
    /// after (2 for a `Conv2d`, 1 for a `Conv1d`, 0 for an `nn.Linear`) → linear `[in, out]`.
    Linear(String, usize),
    /// A depthwise `Conv1d` weight `[E, 1, K]` → `[K, E]` (tap 0 = oldest in both).
    Depthwise(String),
    /// `[1, 1, 1, C]` → `[C]`.
    Flatten(String),
    /// `1 − x` (the CAM's `alph`, which ronet's β replaces).
    OneMinus(String),
    /// `running_mean − bias`: the conv bias moved into the BatchNorm after it.
    MeanMinusBias { mean: String, bias: String },
}

impl Rule {
    /// The authors' tensors the rule reads.
    pub fn sources(&self) -> Vec<&str> {
        match self {
            Rule::Copy(s)
            | Rule::Linear(s, _)
            | Rule::Depthwise(s)
            | Rule::Flatten(s)
            | Rule::OneMinus(s) => vec![s],
            Rule::MeanMinusBias { mean, bias } => vec![mean, bias],
        }
    }
}

/// What [`to_authors`] converts: a parameter's values or its gradient.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    Value,
    Gradient,
}

/// ronet's tensors by parameter path (`ours`: the parameters of a network of `config`, or their
/// gradients) under the authors' names and in their layouts: the import's map inverted. The
/// gradient of `alph` is minus the sum of both scales' β gradients (its value is 1 − β, the same
/// for both, [`crate::training::tie_shared`]). The `Conv1d` bias the import moved into a running
/// mean gets the gradient 0 — a BatchNorm with batch statistics removes any constant — and no
/// value (ronet does not hold it). Tensors absent from `ours` are left out.
pub fn to_authors(
    config: &ModelConfig,
    ours: &BTreeMap<String, Array>,
    quantity: Quantity,
) -> BTreeMap<String, Array> {
    let mut out: BTreeMap<String, Array> = BTreeMap::new();
    for (path, rule) in weight_map(config) {
        if let Rule::MeanMinusBias { bias, .. } = &rule {
            let gamma = path.replace(".running_mean", ".gamma");
            if let (Quantity::Gradient, Some(g)) = (quantity, ours.get(&gamma)) {
                let zeros = Array {
                    shape: g.shape.clone(),
                    values: vec![0.0; g.values.len()],
                };
                out.insert(bias.clone(), zeros);
            }
            continue;
        }
        let Some(a) = ours.get(&path) else {
            continue;
        };
        let (name, array) = match &rule {
            Rule::Copy(name) => (name, a.clone()),
            Rule::Linear(name, kernel) => {
                let [d_in, d_out] = [a.shape[0], a.shape[1]];
                let mut shape = vec![d_out, d_in];
                shape.extend(std::iter::repeat_n(1, *kernel));
                let values = transpose(&a.values, d_in, d_out);
                (name, Array { shape, values })
            }
            Rule::Depthwise(name) => {
                let [k, e] = [a.shape[0], a.shape[1]];
                let values = transpose(&a.values, k, e);
                let shape = vec![e, 1, k];
                (name, Array { shape, values })
            }
            Rule::Flatten(name) => {
                let shape = vec![1, 1, 1, a.values.len()];
                let values = a.values.clone();
                (name, Array { shape, values })
            }
            Rule::OneMinus(name) => {
                let values = match quantity {
                    Quantity::Value => a.values.iter().map(|v| 1.0 - v).collect(),
                    Quantity::Gradient => a.values.iter().map(|g| -g).collect(),
                };
                let shape = a.shape.clone();
                (name, Array { shape, values })
            }
            Rule::MeanMinusBias { .. } => unreachable!("handled above"),
        };
        out.insert(name.clone(), array);
    }
    out
}

/// A float tensor of the checkpoint: shape and row-major values.
struct Source {
    shape: Vec<usize>,
    values: Vec<f32>,
}

/// Reads `path` (the authors' `state_dict`) into a ronet network of [`ModelConfig::authors_code`]
/// on `device`.
pub fn import_pytorch(path: &Path, device: &Device) -> Result<Trainee, ImportError> {
    let reader = PytorchReader::new(path).map_err(|e| ImportError::Unreadable {
        path: path.into(),
        message: e.to_string(),
    })?;
    let tensors = unwrap_state_dict(reader.into_tensors());
    let config = ModelConfig::authors_code();
    let map = weight_map(&config);

    let names: Vec<String> = tensors.keys().cloned().collect();
    check_names(path, &names, &map)?;
    let needed: BTreeSet<&str> = map.values().flat_map(Rule::sources).collect();

    let mut sources = BTreeMap::new();
    for name in needed {
        let tensor = &tensors[name];
        let bytes = tensor.read().map_err(|e| ImportError::Read {
            path: path.into(),
            name: name.into(),
            message: e.to_string(),
        })?;
        let Some(values) = float_values(tensor.dtype(), &bytes) else {
            return Err(ImportError::DType {
                path: path.into(),
                name: name.into(),
                dtype: tensor.dtype(),
            });
        };
        if values.iter().any(|v| !v.is_finite()) {
            return Err(ImportError::NonFinite {
                path: path.into(),
                name: name.into(),
            });
        }
        sources.insert(
            name,
            Source {
                shape: tensor.shape().to_vec(),
                values,
            },
        );
    }

    let mut network = config.init(device);
    let mut named = NamedLossWeights {
        loss_weights: LossWeights::new(device),
    };
    let loss_names: BTreeSet<String> = named
        .collect(None, None, false)
        .into_iter()
        .map(|t| t.name)
        .collect();
    let targets: BTreeMap<String, Vec<usize>> = network
        .collect(None, None, false)
        .into_iter()
        .chain(named.collect(None, None, false))
        .map(|t| (t.name.clone(), t.shape.to_vec()))
        .collect();
    if let Some(missing) = targets.keys().find(|k| !map.contains_key(*k)) {
        return Err(ImportError::Internal(missing.clone()));
    }
    let (mut packs, mut loss_packs) = (Vec::with_capacity(map.len()), Vec::new());
    for (ours, rule) in &map {
        let Some(expected) = targets.get(ours) else {
            return Err(ImportError::Internal(ours.clone()));
        };
        let values = convert(path, rule, expected, &sources)?;
        let (bytes, shape, dtype) = TensorData::new(values, expected.clone()).into_parts();
        let pack = burn_pack::Tensor::new(ours.clone(), dtype, shape, None, bytes);
        if loss_names.contains(ours) {
            loss_packs.push(pack);
        } else {
            packs.push(pack);
        }
    }
    let results = [
        network.apply(packs, None, None, false),
        named.apply(loss_packs, None, None, false),
    ];
    for result in results {
        if !result.errors.is_empty() || !result.missing.is_empty() || !result.unused.is_empty() {
            return Err(ImportError::Internal(format!(
                "applying the weights: errors {:?}, missing {:?}, unused {:?}",
                result.errors, result.missing, result.unused
            )));
        }
    }
    Ok(Trainee {
        network,
        loss_weights: named.loss_weights,
    })
}

/// A float tensor's values as f32: float32 as it is, float64 rounded, float16 and bfloat16 (a
/// checkpoint saved with `.half()` or in mixed precision) widened exactly. `None` for other types.
pub fn float_values(dtype: TorchDType, bytes: &[u8]) -> Option<Vec<f32>> {
    let halves = || {
        bytes
            .chunks_exact(2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]))
    };
    Some(match dtype {
        TorchDType::F32 => bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect(),
        TorchDType::F64 => bytes
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")) as f32)
            .collect(),
        TorchDType::F16 => halves().map(f16_to_f32).collect(),
        TorchDType::BF16 => halves()
            .map(|h| f32::from_bits(u32::from(h) << 16))
            .collect(),
        _ => return None,
    })
}

/// IEEE binary16 → binary32 (every value is representable).
fn f16_to_f32(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exponent = i32::from((h >> 10) & 0x1f);
    let fraction = f32::from(h & 0x3ff);
    match exponent {
        0 => sign * fraction * 2f32.powi(-24),
        0x1f if fraction == 0.0 => sign * f32::INFINITY,
        0x1f => f32::NAN,
        _ => sign * (1.0 + fraction / 1024.0) * 2f32.powi(exponent - 15),
    }
}

/// The network's `state_dict` inside a file: a `DataParallel` net's names carry `module.`, a
/// training checkpoint wraps them (`{"state_dict": …, "optimizer": …}`, the reader's names then
/// start with `state_dict.`). The prefix is the one in front of the authors' top-level `w_x`; the
/// file's other entries (optimizer state, counters) are left out. Without a `w_x` the names stay.
pub fn unwrap_state_dict<T>(tensors: HashMap<String, T>) -> HashMap<String, T> {
    let prefix = tensors
        .keys()
        .filter_map(|k| k.strip_suffix("w_x"))
        .filter(|p| p.is_empty() || p.ends_with('.'))
        .min_by_key(|p| p.len())
        .map(str::to_string);
    match prefix {
        Some(prefix) if !prefix.is_empty() => tensors
            .into_iter()
            .filter_map(|(name, t)| name.strip_prefix(&prefix).map(|n| (n.to_string(), t)))
            .collect(),
        _ => tensors,
    }
}

/// Every tensor `map` needs is in `names`, and every other name is one of the authors' unused
/// ones: else the error names the first missing (in the map's order) or unknown (sorted) tensor.
pub fn check_names(
    path: &Path,
    names: &[String],
    map: &BTreeMap<String, Rule>,
) -> Result<(), ImportError> {
    let mut sorted: Vec<&String> = names.iter().collect();
    sorted.sort();
    let present: BTreeSet<&str> = names.iter().map(String::as_str).collect();
    for rule in map.values() {
        for name in rule.sources() {
            if !present.contains(name) {
                return Err(ImportError::Missing {
                    path: path.into(),
                    name: name.into(),
                    count: names.len(),
                    first: sorted.first().map(|s| s.to_string()).unwrap_or_default(),
                });
            }
        }
    }
    let needed: BTreeSet<&str> = map.values().flat_map(Rule::sources).collect();
    match sorted
        .iter()
        .find(|n| !needed.contains(n.as_str()) && !is_unused(n))
    {
        Some(extra) => Err(ImportError::Unexpected {
            path: path.into(),
            name: extra.to_string(),
        }),
        None => Ok(()),
    }
}

/// The values of ronet's parameter (shape `expected`) by `rule`, shapes checked.
fn convert(
    path: &Path,
    rule: &Rule,
    expected: &[usize],
    sources: &BTreeMap<&str, Source>,
) -> Result<Vec<f32>, ImportError> {
    let bad = |name: &str, got: &[usize], want: Vec<usize>, why: &str| ImportError::Shape {
        path: path.into(),
        name: name.into(),
        got: got.to_vec(),
        expected: want,
        why: why.into(),
    };
    let source = |name: &str| &sources[name];
    let numel: usize = expected.iter().product();
    match rule {
        Rule::Copy(name) | Rule::OneMinus(name) => {
            let s = source(name);
            // A scalar parameter may be stored as `[]` or `[1]`.
            let same = s.shape == expected || (numel == 1 && s.values.len() == 1);
            if !same {
                return Err(bad(name, &s.shape, expected.to_vec(), "same layout"));
            }
            Ok(match rule {
                Rule::OneMinus(_) => s.values.iter().map(|v| 1.0 - v).collect(),
                _ => s.values.clone(),
            })
        }
        Rule::Flatten(name) => {
            let s = source(name);
            if s.values.len() != numel || s.shape.iter().filter(|&&d| d != 1).count() > 1 {
                return Err(bad(
                    name,
                    &s.shape,
                    vec![1, 1, 1, numel],
                    "a per-channel affine",
                ));
            }
            Ok(s.values.clone())
        }
        Rule::Linear(name, _) => {
            let s = source(name);
            let [d_in, d_out] = [expected[0], expected[1]];
            let ok = s.shape.len() >= 2
                && s.shape[0] == d_out
                && s.shape[1] == d_in
                && s.shape[2..].iter().all(|&d| d == 1);
            if !ok {
                return Err(bad(
                    name,
                    &s.shape,
                    vec![d_out, d_in],
                    "a [out, in, 1…] weight",
                ));
            }
            Ok(transpose(&s.values, d_out, d_in))
        }
        Rule::Depthwise(name) => {
            let s = source(name);
            let [k, e] = [expected[0], expected[1]];
            if s.shape != [e, 1, k] {
                return Err(bad(
                    name,
                    &s.shape,
                    vec![e, 1, k],
                    "a depthwise Conv1d weight",
                ));
            }
            Ok(transpose(&s.values, e, k))
        }
        Rule::MeanMinusBias { mean, bias } => {
            let (m, b) = (source(mean), source(bias));
            for s in [(mean, m), (bias, b)] {
                if s.1.shape != expected {
                    return Err(bad(s.0, &s.1.shape, expected.to_vec(), "one per channel"));
                }
            }
            Ok(m.values.iter().zip(&b.values).map(|(m, b)| m - b).collect())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_precision_weights_are_widened() {
        // 1, −2.5, 65504 (the largest), 2^-24 (the smallest subnormal), −0, +inf.
        let f16: Vec<u8> = [0x3C00u16, 0xC100, 0x7BFF, 0x0001, 0x8000, 0x7C00]
            .iter()
            .flat_map(|h| h.to_le_bytes())
            .collect();
        let values = float_values(TorchDType::F16, &f16).unwrap();
        assert_eq!(values[..4], [1.0, -2.5, 65504.0, 2f32.powi(-24)]);
        assert!(values[4] == 0.0 && values[4].is_sign_negative());
        assert_eq!(values[5], f32::INFINITY);
        let bf16: Vec<u8> = [0x3F80u16, 0xC020]
            .iter()
            .flat_map(|h| h.to_le_bytes())
            .collect();
        assert_eq!(float_values(TorchDType::BF16, &bf16).unwrap(), [1.0, -2.5]);
        assert_eq!(float_values(TorchDType::I64, &[0; 8]), None);
    }

    #[test]
    fn transpose_swaps_rows_and_columns() {
        assert_eq!(
            transpose(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 2, 3),
            vec![1.0, 4.0, 2.0, 5.0, 3.0, 6.0]
        );
    }

    #[test]
    fn a_foreign_state_dict_is_named_by_its_first_offending_tensor() {
        let map = weight_map(&ModelConfig::authors_code());
        let path = Path::new("other.pth");
        let foreign = vec!["fc.weight".to_string(), "fc.bias".to_string()];
        let err = check_names(path, &foreign, &map).unwrap_err().to_string();
        assert!(
            err.contains("other.pth") && err.contains("no tensor `") && err.contains("fc.bias"),
            "{err}"
        );
        // The authors' names plus one of another model's.
        let mut names: Vec<String> = map
            .values()
            .flat_map(Rule::sources)
            .map(String::from)
            .collect();
        names.push("encoder.generate_anchor.folding1.0.weight".into()); // unused on purpose
        check_names(path, &names, &map).unwrap();
        names.push("decoder.0.weight".into());
        let err = check_names(path, &names, &map).unwrap_err().to_string();
        assert!(err.contains("`decoder.0.weight` is not part of"), "{err}");
        names.retain(|n| n != "fc_layer.alph");
        let err = check_names(path, &names, &map).unwrap_err().to_string();
        assert!(err.contains("no tensor `fc_layer.alph`"), "{err}");
    }

    #[test]
    fn a_wrapped_state_dict_is_found_inside_its_wrapper() {
        let names = |keys: &[&str]| -> HashMap<String, ()> {
            keys.iter().map(|k| (k.to_string(), ())).collect()
        };
        let sorted = |m: HashMap<String, ()>| {
            let mut k: Vec<String> = m.into_keys().collect();
            k.sort();
            k
        };
        let plain = names(&["w_x", "mp_q.0.composed_module.0.bias"]);
        assert_eq!(
            sorted(unwrap_state_dict(plain.clone())),
            sorted(plain.clone())
        );
        let parallel = names(&["module.w_x", "module.mp_q.0.composed_module.0.bias"]);
        assert_eq!(sorted(unwrap_state_dict(parallel)), sorted(plain.clone()));
        let wrapped = names(&[
            "state_dict.w_x",
            "state_dict.mp_q.0.composed_module.0.bias",
            "optimizer.state.0.exp_avg",
        ]);
        assert_eq!(sorted(unwrap_state_dict(wrapped)), sorted(plain));
        let foreign = names(&["fc.weight"]);
        assert_eq!(
            sorted(unwrap_state_dict(foreign)),
            vec!["fc.weight".to_string()]
        );
    }

    #[test]
    fn the_map_covers_every_parameter_of_the_authors_network() {
        let config = ModelConfig::authors_code();
        let device = Device::flex();
        let trainee = Trainee::new(config.init(&device), &device);
        let ours: BTreeSet<String> = trainee.snapshots().into_iter().map(|t| t.name).collect();
        let mapped: BTreeSet<String> = weight_map(&config).into_keys().collect();
        assert_eq!(
            ours.difference(&mapped).collect::<Vec<_>>(),
            Vec::<&String>::new(),
            "parameters without a rule"
        );
        assert_eq!(
            mapped.difference(&ours).collect::<Vec<_>>(),
            Vec::<&String>::new(),
            "rules for no parameter"
        );
    }
}
