//! Safetensors files for networks: a documented tensor naming scheme plus a metadata header.
//!
//! Tensor names (all `F32`, PyTorch `nn.Linear` layout, weight `[out, in]`):
//!
//! * `hidden.{i}.weight`, `hidden.{i}.bias`: hidden layer `i` (0-based), ReLU after it;
//! * linear head: `out.weight`, `out.bias`;
//! * dueling head: `advantage.weight` `[n_actions, h]`, `advantage.bias`, `value.weight`
//!   `[1, h]`, `value.bias`; Q = V + A − mean(A) (metadata `head = dueling-mean`) or
//!   Q = V + A (`head = dueling-sum`).
//!
//! Metadata (`__metadata__`, string values): `format = esrl-mlp/1`, `layers` (e.g.
//! `15,64,64,9`), `head` (`linear`, `dueling-mean`, `dueling-sum`), `activation = relu`, and
//! whatever the caller adds (environment, observation layout, algorithm, esrl version). A
//! file without metadata (e.g. written from PyTorch) is read from its tensor names and shapes,
//! with a linear head unless `advantage.*` tensors are present (then `dueling-mean`).

use crate::mlp::{Head, Mlp, MlpSpec};
use safetensors::tensor::{Dtype, SafeTensors};
use std::collections::{BTreeMap, HashMap};

/// Why a network file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum NnFileError {
    /// Not a safetensors file.
    #[error("not a valid safetensors file: {0}")]
    Format(String),
    /// A required tensor is absent.
    #[error("tensor `{0}` is missing; esrl expects hidden.N.weight/bias and out.weight/bias (or advantage.* and value.*); see the tensor naming scheme in the docs")]
    Missing(String),
    /// Wrong dtype or shape.
    #[error("tensor `{name}`: {problem}")]
    Tensor {
        /// Tensor name.
        name: String,
        /// What is wrong.
        problem: String,
    },
    /// Metadata contradicts the tensors.
    #[error("metadata field `{field}`: {problem}")]
    Metadata {
        /// Field.
        field: String,
        /// What is wrong.
        problem: String,
    },
}

fn head_name(h: Head) -> &'static str {
    match h {
        Head::Linear => "linear",
        Head::Dueling { mean_subtract: true } => "dueling-mean",
        Head::Dueling { mean_subtract: false } => "dueling-sum",
    }
}

/// Serialises a network and metadata to safetensors bytes.
pub fn to_safetensors(net: &Mlp, extra: &BTreeMap<String, String>) -> Vec<u8> {
    let spec = net.spec();
    let mut meta: HashMap<String, String> = extra.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    meta.insert("format".into(), "esrl-mlp/1".into());
    let mut layers = vec![spec.input];
    layers.extend(&spec.hidden);
    layers.push(spec.output);
    meta.insert("layers".into(), layers.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(","));
    meta.insert("head".into(), head_name(spec.head).into());
    meta.insert("activation".into(), "relu".into());
    let bytes_of =
        |r: std::ops::Range<usize>| -> Vec<u8> { net.params[r].iter().flat_map(|v| v.to_le_bytes()).collect() };
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    let slots = net.slots();
    for (i, s) in slots[..slots.len() - 1].iter().enumerate() {
        let w: Vec<u8> = net.weight(i).iter().flat_map(|v| v.to_le_bytes()).collect();
        tensors.push((format!("hidden.{i}.weight"), vec![s.n_out, s.n_in], w));
        tensors.push((format!("hidden.{i}.bias"), vec![s.n_out], bytes_of(s.b..s.b + s.n_out)));
    }
    let h = slots[slots.len() - 1];
    debug_assert!(!h.input_major, "the head is stored [out × in]");
    match spec.head {
        Head::Linear => {
            tensors.push(("out.weight".into(), vec![h.n_out, h.n_in], bytes_of(h.w..h.b)));
            tensors.push(("out.bias".into(), vec![h.n_out], bytes_of(h.b..h.b + h.n_out)));
        }
        Head::Dueling { .. } => {
            let n = spec.output;
            tensors.push(("advantage.weight".into(), vec![n, h.n_in], bytes_of(h.w..h.w + n * h.n_in)));
            tensors.push(("advantage.bias".into(), vec![n], bytes_of(h.b..h.b + n)));
            tensors.push(("value.weight".into(), vec![1, h.n_in], bytes_of(h.w + n * h.n_in..h.b)));
            tensors.push(("value.bias".into(), vec![1], bytes_of(h.b + n..h.b + n + 1)));
        }
    }
    serialize_sorted(tensors, meta)
}

/// Writes the safetensors layout (8-byte little-endian header length, JSON header, data)
/// with tensors and metadata keys in sorted order, so equal networks give equal bytes.
fn serialize_sorted(mut tensors: Vec<(String, Vec<usize>, Vec<u8>)>, meta: HashMap<String, String>) -> Vec<u8> {
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    let mut header = serde_json::Map::new();
    let sorted: BTreeMap<String, String> = meta.into_iter().collect();
    header.insert("__metadata__".into(), serde_json::to_value(sorted).expect("string map"));
    let mut offset = 0usize;
    for (name, shape, data) in &tensors {
        header.insert(
            name.clone(),
            serde_json::json!({ "dtype": "F32", "shape": shape, "data_offsets": [offset, offset + data.len()] }),
        );
        offset += data.len();
    }
    let mut text = serde_json::to_string(&serde_json::Value::Object(header)).expect("json header");
    while !text.len().is_multiple_of(8) {
        text.push(' ');
    }
    let mut out = Vec::with_capacity(8 + text.len() + offset);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(text.as_bytes());
    for (_, _, data) in &tensors {
        out.extend_from_slice(data);
    }
    out
}

/// A tensor read from a file: shape and values.
type Tensor = (Vec<usize>, Vec<f32>);

/// Reads a network and its metadata from safetensors bytes.
pub fn from_safetensors(bytes: &[u8]) -> Result<(Mlp, BTreeMap<String, String>), NnFileError> {
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| NnFileError::Format(e.to_string()))?;
    let meta: BTreeMap<String, String> =
        header.metadata().as_ref().map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect()).unwrap_or_default();
    let st = SafeTensors::deserialize(bytes).map_err(|e| NnFileError::Format(e.to_string()))?;
    let get = |name: &str| -> Result<Tensor, NnFileError> {
        let t = st.tensor(name).map_err(|_| NnFileError::Missing(name.to_string()))?;
        if t.dtype() != Dtype::F32 {
            return Err(NnFileError::Tensor {
                name: name.into(),
                problem: format!("dtype {:?}, expected F32 (convert with tensor.float())", t.dtype()),
            });
        }
        let data = t.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        Ok((t.shape().to_vec(), data))
    };
    let names: Vec<String> = st.names().into_iter().map(|s| s.to_string()).collect();
    let n_hidden = (0..).take_while(|i| names.iter().any(|n| n == &format!("hidden.{i}.weight"))).count();
    let dueling = names.iter().any(|n| n == "advantage.weight");
    let head = match meta.get("head").map(String::as_str) {
        None if dueling => Head::Dueling { mean_subtract: true },
        None | Some("linear") => Head::Linear,
        Some("dueling-mean") => Head::Dueling { mean_subtract: true },
        Some("dueling-sum") => Head::Dueling { mean_subtract: false },
        Some(other) => {
            return Err(NnFileError::Metadata {
                field: "head".into(),
                problem: format!("unknown head `{other}` (linear, dueling-mean, dueling-sum)"),
            })
        }
    };
    let mut weights = Vec::new();
    for i in 0..n_hidden {
        weights.push((format!("hidden.{i}"), get(&format!("hidden.{i}.weight"))?, get(&format!("hidden.{i}.bias"))?));
    }
    let head_parts: Vec<(String, Tensor, Tensor)> = match head {
        Head::Linear => vec![("out".into(), get("out.weight")?, get("out.bias")?)],
        Head::Dueling { .. } => vec![
            ("advantage".into(), get("advantage.weight")?, get("advantage.bias")?),
            ("value".into(), get("value.weight")?, get("value.bias")?),
        ],
    };
    let input = weights.first().or(head_parts.first()).map(|w| w.1 .0.get(1).copied().unwrap_or(0)).unwrap_or(0);
    let hidden: Vec<usize> = weights.iter().map(|w| w.1 .0[0]).collect();
    let output = head_parts[0].1 .0[0];
    let spec = MlpSpec { input, hidden, output, head };
    let mut net = Mlp::zeros(spec.clone());
    // Check shapes layer by layer and copy.
    let dims = spec.layer_dims();
    let slots = net.slots().to_vec();
    let check = |name: &str, shape: &[usize], want: &[usize]| -> Result<(), NnFileError> {
        if shape != want {
            return Err(NnFileError::Tensor {
                name: name.into(),
                problem: format!("shape {shape:?}, expected {want:?} to chain with the other layers"),
            });
        }
        Ok(())
    };
    for (l, (name, (ws, wd), (bs, bd))) in weights.iter().enumerate() {
        let (n_in, n_out) = dims[l];
        check(&format!("{name}.weight"), ws, &[n_out, n_in])?;
        check(&format!("{name}.bias"), bs, &[n_out])?;
        net.set_weight(l, wd);
        net.params[slots[l].b..slots[l].b + n_out].copy_from_slice(bd);
    }
    let h = slots[slots.len() - 1];
    let n = spec.output;
    let mut row = 0;
    for (name, (ws, wd), (bs, bd)) in &head_parts {
        let rows = if name == "value" { 1 } else { n };
        check(&format!("{name}.weight"), ws, &[rows, h.n_in])?;
        check(&format!("{name}.bias"), bs, &[rows])?;
        net.params[h.w + row * h.n_in..h.w + (row + rows) * h.n_in].copy_from_slice(wd);
        net.params[h.b + row..h.b + row + rows].copy_from_slice(bd);
        row += rows;
    }
    if let Some(layers) = meta.get("layers") {
        let mut want = vec![spec.input];
        want.extend(&spec.hidden);
        want.push(spec.output);
        let got: Vec<usize> = layers.split(',').filter_map(|v| v.trim().parse().ok()).collect();
        if got != want {
            return Err(NnFileError::Metadata {
                field: "layers".into(),
                problem: format!("says {layers} but the tensors chain as {want:?}"),
            });
        }
    }
    Ok((net, meta))
}

#[cfg(test)]
mod tests {
    use super::*;
    use esrl_env::Rng;
    use safetensors::tensor::TensorView;

    #[test]
    fn round_trip_keeps_every_parameter_and_metadata() {
        for head in [Head::Linear, Head::Dueling { mean_subtract: true }, Head::Dueling { mean_subtract: false }] {
            let net =
                Mlp::new(MlpSpec { input: 15, hidden: vec![64, 64], output: 9, head }, &mut Rng::seed_from_u64(3));
            let mut meta = BTreeMap::new();
            meta.insert("env".to_string(), "racetrack:maze".to_string());
            let bytes = to_safetensors(&net, &meta);
            let (back, m) = from_safetensors(&bytes).unwrap();
            assert_eq!(back, net);
            assert_eq!(m["env"], "racetrack:maze");
            assert_eq!(m["layers"], "15,64,64,9");
        }
    }

    #[test]
    fn foreign_file_without_metadata_is_read_from_shapes() {
        // Hand-built file as PyTorch would write it with our names: 2 -> 3 -> 1.
        let w0: Vec<u8> = [1f32, 2., 3., 4., 5., 6.].iter().flat_map(|v| v.to_le_bytes()).collect();
        let b0: Vec<u8> = [0f32; 3].iter().flat_map(|v| v.to_le_bytes()).collect();
        let w1: Vec<u8> = [1f32, 1., 1.].iter().flat_map(|v| v.to_le_bytes()).collect();
        let b1: Vec<u8> = [0.5f32].iter().flat_map(|v| v.to_le_bytes()).collect();
        let views = vec![
            ("hidden.0.weight", TensorView::new(Dtype::F32, vec![3, 2], &w0).unwrap()),
            ("hidden.0.bias", TensorView::new(Dtype::F32, vec![3], &b0).unwrap()),
            ("out.weight", TensorView::new(Dtype::F32, vec![1, 3], &w1).unwrap()),
            ("out.bias", TensorView::new(Dtype::F32, vec![1], &b1).unwrap()),
        ];
        let bytes = safetensors::tensor::serialize(views, None).unwrap();
        let (net, _) = from_safetensors(&bytes).unwrap();
        assert_eq!(net.spec().describe(), "2-3-1");
        // x = (1, 1): hidden = (3, 7, 11), out = 21 + 0.5.
        let out = net.forward_one(&[1.0, 1.0], &mut Default::default()).to_vec();
        assert_eq!(out, vec![21.5]);
    }

    #[test]
    fn bad_files_give_clear_errors() {
        assert!(matches!(from_safetensors(b"garbage"), Err(NnFileError::Format(_))));
        let w: Vec<u8> = [1f32; 6].iter().flat_map(|v| v.to_le_bytes()).collect();
        let b: Vec<u8> = [0f32; 3].iter().flat_map(|v| v.to_le_bytes()).collect();
        let views = vec![
            ("hidden.0.weight", TensorView::new(Dtype::F32, vec![3, 2], &w).unwrap()),
            ("hidden.0.bias", TensorView::new(Dtype::F32, vec![3], &b).unwrap()),
        ];
        let bytes = safetensors::tensor::serialize(views, None).unwrap();
        let e = from_safetensors(&bytes).unwrap_err();
        assert!(e.to_string().contains("`out.weight` is missing"), "{e}");
        let views = vec![
            ("hidden.0.weight", TensorView::new(Dtype::F32, vec![3, 2], &w).unwrap()),
            ("hidden.0.bias", TensorView::new(Dtype::F32, vec![3], &b).unwrap()),
            ("out.weight", TensorView::new(Dtype::F32, vec![2, 2], &w[..16]).unwrap()),
            ("out.bias", TensorView::new(Dtype::F32, vec![2], &b[..8]).unwrap()),
        ];
        let bytes = safetensors::tensor::serialize(views, None).unwrap();
        let e = from_safetensors(&bytes).unwrap_err();
        assert!(e.to_string().contains("shape [2, 2], expected [2, 3]"), "{e}");
    }
}
