//! Safetensors files for networks: a documented tensor naming scheme plus a metadata header.
//!
//! Tensor names (all `F32`, PyTorch `nn.Linear` layout, weight `[out, in]`):
//!
//! * `hidden.{i}.weight`, `hidden.{i}.bias`: hidden layer `i` (0-based), ReLU after it;
//! * linear head: `out.weight`, `out.bias`;
//! * dueling head: `advantage.weight` `[n_actions, h]`, `advantage.bias`, `value.weight`
//!   `[1, h]`, `value.bias`; Q = V + A − mean(A) (metadata `head = dueling-mean`) or
//!   Q = V + A (`head = dueling-sum`);
//! * dueling with two separate streams (the paper's eq. 13, metadata `streams = separate`):
//!   each stream is a network of its own, `advantage.hidden.{i}.*`, `advantage.out.*`
//!   (`[n_actions, h]`) and `value.hidden.{i}.*`, `value.out.*` (`[1, h]`), no `hidden.*`.
//!
//! Metadata (`__metadata__`, string values): `format = esrl-mlp/1`, `layers` (e.g.
//! `15,64,64,9`), `head` (`linear`, `dueling-mean`, `dueling-sum`), `activation = relu`, and
//! whatever the caller adds (environment, observation layout, algorithm, esrl version). A
//! file without metadata (e.g. written from PyTorch) is read from its tensor names and shapes,
//! with a linear head unless `advantage.*` tensors are present (then `dueling-mean`).

use crate::mlp::{Head, LayerSlot, Mlp, MlpSpec};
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
    /// Hidden layers are not numbered 0, 1, 2, ...
    #[error("tensor `hidden.{missing}.weight` is missing although the file has `hidden.{found}`: hidden layers are numbered 0, 1, 2, ... without gaps")]
    Gap {
        /// The first missing layer.
        missing: usize,
        /// A layer beyond it that the file has.
        found: usize,
    },
    /// Both a linear and a dueling head.
    #[error("the file has both a linear head (out.*) and a dueling head (advantage.*, value.*); keep one")]
    TwoHeads,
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
        Head::Dueling { mean_subtract: true, .. } => "dueling-mean",
        Head::Dueling { mean_subtract: false, .. } => "dueling-sum",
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
    if spec.head.separate_streams() {
        meta.insert("streams".into(), "separate".into());
        return serialize_sorted(two_stream_tensors(net), meta);
    }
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

/// A tensor's shape must be the one that chains with the other layers.
fn check(name: &str, shape: &[usize], want: &[usize]) -> Result<(), NnFileError> {
    if shape != want {
        return Err(NnFileError::Tensor {
            name: name.into(),
            problem: format!("shape {shape:?}, expected {want:?} to chain with the other layers"),
        });
    }
    Ok(())
}

/// The rows and columns of layer `l` (slot `s`, `last` for the head, `n` actions) that belong
/// to the value stream (`value`) or the advantage stream: hidden units `0..h` are the
/// advantage's, `h..2h` the value's; the first layer reads the whole input; the head's value
/// row is its last.
fn stream_block(s: &LayerSlot, l: usize, last: bool, value: bool, n: usize) -> (Vec<usize>, Vec<usize>) {
    let rows: Vec<usize> = match (last, value) {
        (true, true) => vec![n],
        (true, false) => (0..n).collect(),
        (false, true) => (s.n_out / 2..s.n_out).collect(),
        (false, false) => (0..s.n_out / 2).collect(),
    };
    let cols: Vec<usize> = match (l == 0, value) {
        (true, _) => (0..s.n_in).collect(),
        (false, true) => (s.n_in / 2..s.n_in).collect(),
        (false, false) => (0..s.n_in / 2).collect(),
    };
    (rows, cols)
}

/// The tensors of a two-stream dueling network: each stream's blocks as a network of its own.
fn two_stream_tensors(net: &Mlp) -> Vec<(String, Vec<usize>, Vec<u8>)> {
    let slots = net.slots();
    let n_layers = slots.len();
    let n = net.spec().output;
    let mut tensors = Vec::new();
    for (stream, value) in [("advantage", false), ("value", true)] {
        for (l, s) in slots.iter().enumerate() {
            let w = net.weight(l);
            let last = l + 1 == n_layers;
            let (rows, cols) = stream_block(s, l, last, value, n);
            let w = &w;
            let block: Vec<u8> =
                rows.iter().flat_map(|&o| cols.iter().flat_map(move |&i| w[o * s.n_in + i].to_le_bytes())).collect();
            let bias: Vec<u8> = rows.iter().flat_map(|&o| net.params[s.b + o].to_le_bytes()).collect();
            let name = if last { format!("{stream}.out") } else { format!("{stream}.hidden.{l}") };
            tensors.push((format!("{name}.weight"), vec![rows.len(), cols.len()], block));
            tensors.push((format!("{name}.bias"), vec![rows.len()], bias));
        }
    }
    tensors
}

/// Reads a two-stream dueling network (`advantage.hidden.*`, `advantage.out.*`,
/// `value.hidden.*`, `value.out.*`): both streams must have the same hidden widths.
fn read_two_streams(
    names: &[String],
    head: Head,
    get: &dyn Fn(&str) -> Result<Tensor, NnFileError>,
) -> Result<Mlp, NnFileError> {
    let mut ids: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
    for name in names {
        let (stem, part) = name.rsplit_once('.').unwrap_or((name.as_str(), ""));
        let ok_part = part == "weight" || part == "bias";
        let parsed = ["advantage", "value"].into_iter().find_map(|s| {
            let rest = stem.strip_prefix(s)?.strip_prefix('.')?;
            Some((s, rest))
        });
        match parsed {
            Some((s, "out")) if ok_part => {
                ids.entry(s).or_default();
            }
            Some((s, rest)) if ok_part && rest.strip_prefix("hidden.").and_then(|i| i.parse::<usize>().ok()).is_some() => {
                let i = rest.strip_prefix("hidden.").and_then(|i| i.parse::<usize>().ok()).expect("checked");
                ids.entry(s).or_default().push(i);
            }
            _ => {
                return Err(NnFileError::Tensor {
                    name: name.clone(),
                    problem: "is not a tensor of a two-stream dueling network (advantage.hidden.N.*, advantage.out.*, value.hidden.N.*, value.out.*)".into(),
                })
            }
        }
    }
    let mut widths: Vec<Vec<usize>> = Vec::new();
    let mut input = 0;
    for stream in ["advantage", "value"] {
        let mut layer_ids = ids.get(stream).cloned().unwrap_or_default();
        layer_ids.sort_unstable();
        layer_ids.dedup();
        if let Some((k, &i)) = layer_ids.iter().enumerate().find(|(k, &i)| i != *k) {
            return Err(NnFileError::Gap { missing: k, found: i });
        }
        let mut w = Vec::new();
        for i in 0..layer_ids.len() {
            let (shape, _) = get(&format!("{stream}.hidden.{i}.weight"))?;
            if i == 0 {
                input = shape[1];
            }
            w.push(shape[0]);
        }
        widths.push(w);
    }
    if widths[0] != widths[1] || widths[0].is_empty() {
        return Err(NnFileError::Metadata {
            field: "streams".into(),
            problem: format!(
                "the advantage stream's hidden layers {:?} and the value stream's {:?} must have the same, non-empty widths",
                widths[0], widths[1]
            ),
        });
    }
    let (a_out, _) = get("advantage.out.weight")?;
    let spec = MlpSpec { input, hidden: widths[0].clone(), output: a_out[0], head };
    // Every stream tensor's shape against the chain, before allocating the network (its
    // cross-stream blocks make it about four times the file's numbers).
    let n = spec.output;
    for stream in ["advantage", "value"] {
        let mut prev = spec.input;
        for (i, &h) in spec.hidden.iter().enumerate() {
            let name = format!("{stream}.hidden.{i}");
            check(&format!("{name}.weight"), &get(&format!("{name}.weight"))?.0, &[h, prev])?;
            check(&format!("{name}.bias"), &get(&format!("{name}.bias"))?.0, &[h])?;
            prev = h;
        }
        let rows = if stream == "value" { 1 } else { n };
        check(&format!("{stream}.out.weight"), &get(&format!("{stream}.out.weight"))?.0, &[rows, prev])?;
        check(&format!("{stream}.out.bias"), &get(&format!("{stream}.out.bias"))?.0, &[rows])?;
    }
    let mut net = Mlp::zeros(spec.clone());
    let slots = net.slots().to_vec();
    let n_layers = slots.len();
    for (stream, value) in [("advantage", false), ("value", true)] {
        let mut full: Vec<Vec<f32>> = (0..n_layers).map(|l| net.weight(l)).collect();
        for (l, s) in slots.iter().enumerate() {
            let last = l + 1 == n_layers;
            let name = if last { format!("{stream}.out") } else { format!("{stream}.hidden.{l}") };
            let (rows, cols) = stream_block(s, l, last, value, n);
            let (ws, wd) = get(&format!("{name}.weight"))?;
            let (bs, bd) = get(&format!("{name}.bias"))?;
            check(&format!("{name}.weight"), &ws, &[rows.len(), cols.len()])?;
            check(&format!("{name}.bias"), &bs, &[rows.len()])?;
            for (k, &o) in rows.iter().enumerate() {
                for (j, &i) in cols.iter().enumerate() {
                    full[l][o * s.n_in + i] = wd[k * cols.len() + j];
                }
                net.params[s.b + o] = bd[k];
            }
        }
        for (l, w) in full.iter().enumerate() {
            net.set_weight(l, w);
        }
    }
    Ok(net)
}

/// Writes the safetensors layout (8-byte little-endian header length, JSON header, data)
/// with tensors and metadata keys in sorted order, so equal networks give equal bytes.
fn serialize_sorted(mut tensors: Vec<(String, Vec<usize>, Vec<u8>)>, meta: HashMap<String, String>) -> Vec<u8> {
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    let mut header = serde_json::Map::new();
    let mut sorted: BTreeMap<String, String> = meta.into_iter().collect();
    // A checksum of the caller's (a file read back and written again) is replaced.
    sorted.remove(CHECKSUM_KEY);
    let sum = checksum(tensors.iter().map(|(n, s, d)| (n.as_str(), s.as_slice(), d.as_slice())), &sorted);
    sorted.insert(CHECKSUM_KEY.into(), sum);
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

/// The metadata key of a file's content checksum.
pub const CHECKSUM_KEY: &str = "checksum";

/// The content checksum esrl writes into its policy files: FNV-1a over the tensors (name,
/// shape, little-endian data, in name order) and every other metadata entry (in key order).
/// It tells a file changed after esrl wrote it (flipped weight bytes that stay finite, an
/// edited action rule); it is no protection against a deliberate forgery.
fn checksum<'a>(
    tensors: impl Iterator<Item = (&'a str, &'a [usize], &'a [u8])>,
    meta: &BTreeMap<String, String>,
) -> String {
    let mut h = esrl_rng::Fnv::default();
    for (name, shape, data) in tensors {
        h.write(name.as_bytes());
        h.write(&[0]);
        for &d in shape {
            h.write(&(d as u64).to_le_bytes());
        }
        h.write(&[0]);
        h.write(&(data.len() as u64).to_le_bytes());
        h.write(data);
    }
    for (k, v) in meta.iter().filter(|(k, _)| k.as_str() != CHECKSUM_KEY) {
        h.write(k.as_bytes());
        h.write(&[0]);
        h.write(v.as_bytes());
        h.write(&[0]);
    }
    format!("fnv1a64:{:016x}", h.0)
}

/// A tensor read from a file: shape and values.
type Tensor = (Vec<usize>, Vec<f32>);

/// Reads a network and its metadata from safetensors bytes.
pub fn from_safetensors(bytes: &[u8]) -> Result<(Mlp, BTreeMap<String, String>), NnFileError> {
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| NnFileError::Format(e.to_string()))?;
    let meta: BTreeMap<String, String> =
        header.metadata().as_ref().map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect()).unwrap_or_default();
    let st = SafeTensors::deserialize(bytes).map_err(|e| NnFileError::Format(e.to_string()))?;
    // Files esrl wrote carry a checksum; files made elsewhere (PyTorch, by hand) have none.
    if let Some(want) = meta.get(CHECKSUM_KEY) {
        let mut views = st.tensors();
        views.sort_by(|a, b| a.0.cmp(&b.0));
        let got = checksum(views.iter().map(|(n, t)| (n.as_str(), t.shape(), t.data())), &meta);
        if *want != got {
            return Err(NnFileError::Metadata {
                field: CHECKSUM_KEY.into(),
                problem: format!(
                    "{want} does not match the file's contents ({got}): its weights or metadata were changed after esrl wrote it; use the run's own file (or delete the checksum entry to accept a deliberate edit)"
                ),
            });
        }
    }
    for (field, want) in [("format", "esrl-mlp/1"), ("activation", "relu")] {
        if let Some(v) = meta.get(field).filter(|v| v.as_str() != want) {
            return Err(NnFileError::Metadata {
                field: field.into(),
                problem: format!("`{v}` is not supported; esrl networks are `{want}`"),
            });
        }
    }
    let get = |name: &str| -> Result<Tensor, NnFileError> {
        let t = st.tensor(name).map_err(|_| NnFileError::Missing(name.to_string()))?;
        let bad = |problem: String| NnFileError::Tensor { name: name.into(), problem };
        if t.dtype() != Dtype::F32 {
            return Err(bad(format!("dtype {:?}, expected F32 (convert with tensor.float())", t.dtype())));
        }
        let rank = if name.ends_with(".weight") { 2 } else { 1 };
        let shape = t.shape().to_vec();
        if shape.len() != rank || shape.contains(&0) {
            let kind = if rank == 2 { "a weight is [out, in]" } else { "a bias is [out]" };
            return Err(bad(format!("shape {shape:?}: {kind}, with every size at least 1")));
        }
        let n = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        if n.and_then(|n| n.checked_mul(4)) != Some(t.data().len()) {
            return Err(bad(format!("shape {shape:?} does not match its {} data bytes", t.data().len())));
        }
        let data: Vec<f32> = t.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("value {i} is {} (every weight must be a finite number)", data[i])));
        }
        Ok((shape, data))
    };
    let names: Vec<String> = st.names().into_iter().map(|s| s.to_string()).collect();
    let two = names.iter().any(|n| {
        ["advantage.hidden.", "value.hidden.", "advantage.out.", "value.out."].iter().any(|p| n.starts_with(p))
    });
    if two {
        if meta.get("streams").is_some_and(|v| v != "separate") {
            return Err(NnFileError::Metadata {
                field: "streams".into(),
                problem: "the tensors are two separate streams; the value must be `separate`".into(),
            });
        }
        let head = match meta.get("head").map(String::as_str) {
            None | Some("dueling-mean") => Head::Dueling { mean_subtract: true, separate: true },
            Some("dueling-sum") => Head::Dueling { mean_subtract: false, separate: true },
            Some(other) => {
                return Err(NnFileError::Metadata {
                    field: "head".into(),
                    problem: format!("`{other}` with two dueling streams (dueling-mean, dueling-sum)"),
                })
            }
        };
        let net = read_two_streams(&names, head, &get)?;
        check_layers_metadata(&meta, net.spec())?;
        return Ok((net, meta));
    }
    let mut layer_ids = Vec::new();
    for name in &names {
        let (stem, part) = name.rsplit_once('.').unwrap_or((name.as_str(), ""));
        let known_part = part == "weight" || part == "bias";
        let id = stem.strip_prefix("hidden.").map(|i| i.parse::<usize>().ok());
        match (stem, id, known_part) {
            (_, Some(Some(i)), true) => layer_ids.push(i),
            ("out" | "advantage" | "value", None, true) => {}
            _ => {
                return Err(NnFileError::Tensor {
                    name: name.clone(),
                    problem: "is not a tensor of an esrl network (hidden.N.weight/bias, out.*, advantage.*, value.*)"
                        .into(),
                })
            }
        }
    }
    layer_ids.sort_unstable();
    layer_ids.dedup();
    let n_hidden = layer_ids.len();
    if let Some((k, &i)) = layer_ids.iter().enumerate().find(|(k, &i)| i != *k) {
        return Err(NnFileError::Gap { missing: k, found: i });
    }
    let dueling = names.iter().any(|n| n.starts_with("advantage.") || n.starts_with("value."));
    if dueling && names.iter().any(|n| n.starts_with("out.")) {
        return Err(NnFileError::TwoHeads);
    }
    let head = match meta.get("head").map(String::as_str) {
        None if dueling => Head::Dueling { mean_subtract: true, separate: two },
        None | Some("linear") => Head::Linear,
        Some("dueling-mean") => Head::Dueling { mean_subtract: true, separate: two },
        Some("dueling-sum") => Head::Dueling { mean_subtract: false, separate: two },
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
    // Every shape is now 2-D (weights) or 1-D (biases), non-empty and backed by its bytes.
    let input = weights.first().unwrap_or(&head_parts[0]).1 .0[1];
    let hidden: Vec<usize> = weights.iter().map(|w| w.1 .0[0]).collect();
    let output = head_parts[0].1 .0[0];
    let spec = MlpSpec { input, hidden, output, head };
    // Check shapes layer by layer before allocating anything of the network's size.
    let dims = spec.layer_dims();
    for (l, (name, (ws, _), (bs, _))) in weights.iter().enumerate() {
        let (n_in, n_out) = dims[l];
        check(&format!("{name}.weight"), ws, &[n_out, n_in])?;
        check(&format!("{name}.bias"), bs, &[n_out])?;
    }
    let last_in = spec.hidden.last().copied().unwrap_or(spec.input);
    for (name, (ws, _), (bs, _)) in &head_parts {
        let rows = if name == "value" { 1 } else { spec.output };
        check(&format!("{name}.weight"), ws, &[rows, last_in])?;
        check(&format!("{name}.bias"), bs, &[rows])?;
    }
    let mut net = Mlp::zeros(spec.clone());
    let slots = net.slots().to_vec();
    for (l, (_, (_, wd), (_, bd))) in weights.iter().enumerate() {
        let n_out = dims[l].1;
        net.set_weight(l, wd);
        net.params[slots[l].b..slots[l].b + n_out].copy_from_slice(bd);
    }
    let h = slots[slots.len() - 1];
    let n = spec.output;
    let mut row = 0;
    for (name, (_, wd), (_, bd)) in &head_parts {
        let rows = if name == "value" { 1 } else { n };
        net.params[h.w + row * h.n_in..h.w + (row + rows) * h.n_in].copy_from_slice(wd);
        net.params[h.b + row..h.b + row + rows].copy_from_slice(bd);
        row += rows;
    }
    check_layers_metadata(&meta, &spec)?;
    Ok((net, meta))
}

/// The metadata's `layers`, if present, must be the network's.
fn check_layers_metadata(meta: &BTreeMap<String, String>, spec: &MlpSpec) -> Result<(), NnFileError> {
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
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use esrl_rng::Rng;
    use safetensors::tensor::TensorView;

    #[test]
    fn round_trip_keeps_every_parameter_and_metadata() {
        for head in [
            Head::Linear,
            Head::Dueling { mean_subtract: true, separate: false },
            Head::Dueling { mean_subtract: false, separate: false },
            Head::Dueling { mean_subtract: true, separate: true },
            Head::Dueling { mean_subtract: false, separate: true },
        ] {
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
    fn the_checksum_catches_any_changed_byte_of_weights_or_metadata() {
        let net =
            Mlp::new(MlpSpec { input: 3, hidden: vec![4], output: 2, head: Head::Linear }, &mut Rng::seed_from_u64(5));
        let mut meta = BTreeMap::new();
        meta.insert("action_rule".to_string(), "greedy".to_string());
        let bytes = to_safetensors(&net, &meta);
        let (_, m) = from_safetensors(&bytes).unwrap();
        assert!(m[CHECKSUM_KEY].starts_with("fnv1a64:"));
        // Written again from what was read: the same bytes (the checksum is recomputed).
        assert_eq!(to_safetensors(&net, &m), bytes);
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        // Every byte of the data, flipped in its lowest bit (a weight that stays finite).
        for i in 8 + n..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 1;
            let e = from_safetensors(&b).unwrap_err().to_string();
            assert!(e.contains("checksum"), "byte {i}: {e}");
        }
        // An edited metadata value of the same length.
        let text = String::from_utf8(bytes[8..8 + n].to_vec()).unwrap().replace("\"greedy\"", "\"sample\"");
        let mut b = bytes[..8].to_vec();
        b.extend_from_slice(text.as_bytes());
        b.extend_from_slice(&bytes[8 + n..]);
        let e = from_safetensors(&b).unwrap_err().to_string();
        assert!(e.contains("checksum") && e.contains("changed after esrl wrote it"), "{e}");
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

    fn f32_bytes(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    /// A 2-3-1 file (hidden.0, out) with one tensor replaced or added, and metadata.
    fn file_with(
        replace: Option<(&str, Vec<usize>, Vec<u8>)>,
        extra: Option<(&str, Vec<usize>, Vec<u8>)>,
        meta: Option<HashMap<String, String>>,
    ) -> Vec<u8> {
        let mut t: Vec<(String, Vec<usize>, Vec<u8>)> = vec![
            ("hidden.0.weight".into(), vec![3, 2], f32_bytes(&[1., 2., 3., 4., 5., 6.])),
            ("hidden.0.bias".into(), vec![3], f32_bytes(&[0.; 3])),
            ("out.weight".into(), vec![1, 3], f32_bytes(&[1.; 3])),
            ("out.bias".into(), vec![1], f32_bytes(&[0.5])),
        ];
        if let Some((name, shape, data)) = replace {
            let slot = t.iter_mut().find(|x| x.0 == name).expect("a tensor of the file");
            slot.1 = shape;
            slot.2 = data;
        }
        if let Some((name, shape, data)) = extra {
            t.push((name.into(), shape, data));
        }
        let views: Vec<(String, TensorView)> =
            t.iter().map(|(n, s, d)| (n.clone(), TensorView::new(Dtype::F32, s.clone(), d).unwrap())).collect();
        safetensors::tensor::serialize(views, meta).unwrap()
    }

    fn error_of(bytes: &[u8]) -> String {
        from_safetensors(bytes).expect_err("the file must be refused").to_string()
    }

    #[test]
    fn crafted_shapes_are_refused_before_allocating() {
        assert!(from_safetensors(&file_with(None, None, None)).is_ok());
        // A scalar where a weight matrix belongs (panicked with an index out of bounds).
        let e = error_of(&file_with(Some(("hidden.0.weight", vec![], f32_bytes(&[1.]))), None, None));
        assert!(e.contains("`hidden.0.weight`") && e.contains("[out, in]"), "{e}");
        // A zero-sized dimension (panicked: chunk size must be non-zero).
        let e = error_of(&file_with(Some(("hidden.0.weight", vec![0, 2], vec![])), None, None));
        assert!(e.contains("every size at least 1"), "{e}");
        let e = error_of(&file_with(Some(("out.bias", vec![0], vec![])), None, None));
        assert!(e.contains("`out.bias`"), "{e}");
        // A bias with two dimensions.
        let e = error_of(&file_with(Some(("hidden.0.bias", vec![3, 1], f32_bytes(&[0.; 3]))), None, None));
        assert!(e.contains("a bias is [out]"), "{e}");
    }

    #[test]
    fn a_huge_declared_shape_is_refused_without_allocating_it() {
        // Header edited by hand: a [4e9, 4e9] weight over 24 bytes of data.
        let bytes = file_with(None, None, None);
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let header = std::str::from_utf8(&bytes[8..8 + n]).unwrap();
        let edited = header.replacen("[3,2]", "[4000000000,4000000000]", 1);
        assert_ne!(edited, header);
        let mut text = edited.trim_end().to_string();
        while !text.len().is_multiple_of(8) {
            text.push(' ');
        }
        let mut crafted = (text.len() as u64).to_le_bytes().to_vec();
        crafted.extend_from_slice(text.as_bytes());
        crafted.extend_from_slice(&bytes[8 + n..]);
        assert!(from_safetensors(&crafted).is_err());
    }

    #[test]
    fn gaps_unknown_tensors_and_non_finite_weights_are_errors() {
        let e = error_of(&file_with(None, Some(("hidden.5.weight", vec![3, 3], f32_bytes(&[0.; 9]))), None));
        assert!(
            e.contains("`hidden.1.weight` is missing") && e.contains("`hidden.5`") && e.contains("without gaps"),
            "{e}"
        );
        let e = error_of(&file_with(None, Some(("value.bias", vec![1], f32_bytes(&[0.]))), None));
        assert!(e.contains("both a linear head"), "{e}");
        let e = error_of(&file_with(None, Some(("hiden.1.weight", vec![1], f32_bytes(&[0.]))), None));
        assert!(e.contains("`hiden.1.weight`") && e.contains("is not a tensor of an esrl network"), "{e}");
        for bad in [f32::INFINITY, f32::NAN, f32::NEG_INFINITY] {
            let e = error_of(&file_with(Some(("out.weight", vec![1, 3], f32_bytes(&[1., bad, 1.]))), None, None));
            assert!(e.contains("`out.weight`") && e.contains("value 1 is") && e.contains("finite"), "{e}");
        }
    }

    #[test]
    fn unsupported_activation_or_format_is_an_error_not_relu() {
        for (k, v) in [("activation", "tanh"), ("format", "esrl-mlp/9")] {
            let meta = HashMap::from([(k.to_string(), v.to_string())]);
            let e = error_of(&file_with(None, None, Some(meta)));
            assert!(e.contains(&format!("metadata field `{k}`")) && e.contains(v), "{e}");
        }
        let meta = HashMap::from([("activation".to_string(), "relu".to_string())]);
        assert!(from_safetensors(&file_with(None, None, Some(meta))).is_ok());
    }
}
