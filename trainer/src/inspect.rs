//! `pucl inspect`: a model file's header and metadata as text, or everything (weights and scales
//! included) as JSON.

use pucl_core::{Activation, Channel, ConstraintModel, ModelError, ModelKind};
use serde_json::{json, Value};

/// Describes a `.pucl` file: a human-readable summary, or with `json` a JSON document holding the
/// header, the metadata and every layer's stored weights and channel parameters.
pub fn describe(bytes: &[u8], as_json: bool) -> Result<String, ModelError> {
    let m = ConstraintModel::from_bytes(bytes)?;
    let v = to_json(&m, bytes.len(), as_json);
    if as_json {
        return Ok(serde_json::to_string_pretty(&v).expect("JSON values serialise"));
    }
    let names: Vec<&str> = m.state_names().collect();
    let inputs: Vec<String> = m
        .inputs()
        .iter()
        .map(|&i| names.get(i as usize).map_or_else(|| format!("s[{i}]"), |n| n.to_string()))
        .collect();
    let shape: Vec<String> = (0..m.layer_count())
        .filter_map(|i| m.layer_shape(i))
        .map(|(i, o, a)| match a {
            Activation::Identity => format!("{i}→{o}"),
            Activation::LeakyRelu { slope } => format!("{i}→{o} LeakyReLU({slope})"),
        })
        .collect();
    let mut s = String::new();
    s += &format!("format      .pucl v{} ({}), {} bytes\n", pucl_core::FORMAT_VERSION, kind(m.kind()), bytes.len());
    s += &format!("environment {} (seed {})\n", m.env(), m.seed());
    s += &format!("state       [{}] (dimension {})\n", names.join(", "), m.state_dim());
    s += &format!("inputs      [{}]\n", inputs.join(", "));
    s += &format!("layers      {}\n", shape.join(", "));
    s += &format!("threshold   d = {} (logit {:.4})", m.threshold(), m.logit_threshold());
    if let Some(t) = m.threshold_int() {
        s += &format!(", integer {t}");
    }
    s.push('\n');
    if let Some(b) = m.logit_error_bound() {
        s += &format!("error bound |logit_int8 − logit_f32| ≤ {b:.4} inside the calibrated box\n");
    }
    for j in 0..m.inputs().len() {
        if let (Some((mean, scale)), Some((lo, hi))) = (m.normalisation(j), m.input_range(j)) {
            s += &format!("input {}     mean {mean:.4}, scale {scale:.4}, calibrated [{lo:.3}, {hi:.3}]\n", inputs[j]);
        }
    }
    s += &format!(
        "measured    float IoU {:.4}, int8 IoU {:.4}, float/int8 agreement {:.4}",
        m.float_iou(),
        m.quant_iou(),
        m.agreement()
    );
    Ok(s)
}

fn kind(k: ModelKind) -> &'static str {
    match k {
        ModelKind::Int8 => "int8",
        ModelKind::F32 => "f32",
    }
}

fn num(x: f32) -> Value {
    // JSON has no NaN/inf: unknown figures become null.
    if x.is_finite() { json!(x) } else { Value::Null }
}

fn to_json(m: &ConstraintModel<'_>, size: usize, with_weights: bool) -> Value {
    let inputs: Vec<Value> = (0..m.inputs().len())
        .map(|j| {
            let (mean, scale) = m.normalisation(j).unwrap_or((f32::NAN, f32::NAN));
            let (lo, hi) = m.input_range(j).unwrap_or((f32::NAN, f32::NAN));
            json!({"index": m.inputs()[j], "mean": num(mean), "scale": num(scale), "range": [num(lo), num(hi)]})
        })
        .collect();
    let layers: Vec<Value> = (0..m.layer_count())
        .filter_map(|i| m.layer(i))
        .map(|l| {
            let activation = match l.activation() {
                Activation::Identity => json!("identity"),
                Activation::LeakyRelu { slope } => json!({"leaky_relu": slope}),
            };
            let mut v = json!({"in": l.in_dim(), "out": l.out_dim(), "activation": activation});
            if with_weights {
                let weights: Vec<Vec<Value>> = (0..l.out_dim())
                    .map(|o| (0..l.in_dim()).map(|i| num(l.stored_weight(o, i).unwrap_or(f32::NAN))).collect())
                    .collect();
                let channels: Vec<Value> = (0..l.out_dim())
                    .filter_map(|o| l.channel(o))
                    .map(|c| match c {
                        Channel::Int8 { bias, mult } => json!({"bias": bias, "mult": mult}),
                        Channel::F32 { bias } => json!({"bias": num(bias)}),
                    })
                    .collect();
                v["weights"] = json!(weights);
                v["channels"] = json!(channels);
                if m.kind() == ModelKind::Int8 {
                    v["shift"] = json!(l.shift());
                }
            }
            v
        })
        .collect();
    json!({
        "format_version": pucl_core::FORMAT_VERSION,
        "kind": kind(m.kind()),
        "bytes": size,
        "env": m.env(),
        "seed": m.seed(),
        "state_dim": m.state_dim(),
        "state_names": m.state_names().collect::<Vec<_>>(),
        "inputs": inputs,
        "input_scale": m.input_scale().map(num),
        "threshold": num(m.threshold()),
        "logit_threshold": num(m.logit_threshold()),
        "threshold_int": m.threshold_int(),
        "logit_scale": m.logit_scale().map(num),
        "logit_error_bound": m.logit_error_bound().map(num),
        "float_iou": num(m.float_iou()),
        "quant_iou": num(m.quant_iou()),
        "agreement": num(m.agreement()),
        "layers": layers,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn describes_the_handmade_model() {
        let bytes = include_bytes!("../../core/tests/data/circle-handmade.pucl");
        let text = describe(bytes, false).unwrap();
        assert!(text.contains("point-circle") && text.contains("int8"), "{text}");
        let v: Value = serde_json::from_str(&describe(bytes, true).unwrap()).unwrap();
        assert_eq!(v["kind"], "int8");
        let layers = v["layers"].as_array().unwrap();
        assert_eq!(layers.last().unwrap()["out"], 1);
        assert!(layers[0]["weights"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|row| row.as_array().unwrap().iter())
            .all(|w| w.as_f64().unwrap().abs() <= 127.0));
        assert!(describe(&bytes[..bytes.len() - 1], false).is_err());
    }
}
