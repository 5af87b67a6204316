//! `pucl inspect`: a model file's header and metadata as text, or everything (weights and scales
//! included) as JSON; with `--key`, the file's Ed25519 signature is verified first.
//!
//! Names read from the file (environment, state names) are printed escaped ([`escape`]): a file cannot
//! send terminal escape sequences or bidirectional-text overrides to the terminal. Files larger than
//! [`crate::read::MAX_INSPECT_BYTES`] are refused without being read.

use pucl_core::signed::{self, PUBLIC_KEY_LEN, SIGNATURE_MAGIC, SIGNED_TRAILER_LEN};
use pucl_core::{Activation, Channel, ConstraintModel, ModelError, ModelKind, VerdictInfo};
use serde_json::{json, Value};

/// `s` with every character that could act on a terminal escaped as `\u{…}`: control characters (C0,
/// DEL, C1), bidirectional and zero-width formatting characters, and the backslash itself (`\\`), so
/// that the escaped text is unambiguous.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        let formatting = matches!(c, '\u{200B}'..='\u{200F}' | '\u{202A}'..='\u{202E}' | '\u{2060}'..='\u{2069}' | '\u{FEFF}');
        if c == '\\' {
            out.push_str("\\\\");
        } else if c.is_control() || formatting {
            out.push_str(&format!("\\u{{{:x}}}", c as u32));
        } else {
            out.push(c);
        }
    }
    out
}

/// How much finer than the IoU grid [`evaluate_against_truth`] also measures the intrusion depth.
const FINE_FACTOR: usize = 10;

/// For a model of a built-in environment: its verdicts on the environment's IoU grid measured against
/// the true constraint (IoU, false-feasible and false-infeasible fractions, intrusion depth) as one
/// line. Evaluation only — the trainer never writes these figures into the file (see
/// `crate::export`). `None` when the file does not load or names no built-in environment with a grid.
pub fn evaluate_against_truth(bytes: &[u8]) -> Option<String> {
    let n = signed::model_len(bytes).ok()?;
    let model = ConstraintModel::from_bytes(bytes.get(..n)?).ok()?;
    let env = crate::env::by_name(model.env(), crate::env::Variant::Code).ok()?;
    if env.state_dim() != model.state_dim() {
        return None;
    }
    let grid = env.grid()?;
    let (iou, s) = grid.evaluate(|state| model.is_feasible(state));
    let fine = grid.refined(env.as_ref(), FINE_FACTOR);
    let (_, f) = fine.evaluate(|state| model.is_feasible(state));
    let step = fine
        .axes
        .iter()
        .map(|a| a.step)
        .fold(f32::INFINITY, f32::min);
    Some(format!(
        "vs truth    IoU {iou:.3}, false-feasible {:.2} %, intrusion depth {:.2}, false-infeasible {:.2} % \
         (on the {} grid, against its true constraint: evaluation only); intrusion depth {:.3} on the \
         {FINE_FACTOR}× finer grid (step {step})",
        100.0 * s.false_feasible,
        s.intrusion_depth,
        100.0 * s.false_infeasible,
        escape(model.env()),
        f.intrusion_depth,
    ))
}

/// What `describe` found out about a file's signature.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SignatureStatus {
    /// No signature trailer.
    Unsigned,
    /// A signature trailer with this rollback counter, not checked (no key given).
    NotVerified(u32),
    /// The signature verified against the given key; its rollback counter.
    Verified(u32),
}

/// Describes a `.pucl` file: a human-readable summary, or with `json` a JSON document holding the
/// header, the metadata and every layer's stored weights and channel parameters. With `key`, the file
/// must carry a valid signature by that key (`ModelError::Unsigned` / `BadSignature` otherwise); without
/// it, a signed file is described and its signature reported as not verified.
pub fn describe(
    bytes: &[u8],
    as_json: bool,
    key: Option<&[u8; PUBLIC_KEY_LEN]>,
) -> Result<String, ModelError> {
    let (model_bytes, status) = match key {
        Some(k) => {
            let v = signed::verify(bytes, k)?;
            (v.model, SignatureStatus::Verified(v.counter))
        }
        None => {
            let n = signed::model_len(bytes)?;
            match bytes.get(n..) {
                Some(t) if t.len() == SIGNED_TRAILER_LEN && t[..4] == SIGNATURE_MAGIC => (
                    &bytes[..n],
                    SignatureStatus::NotVerified(u32::from_le_bytes([t[4], t[5], t[6], t[7]])),
                ),
                _ => (bytes, SignatureStatus::Unsigned),
            }
        }
    };
    let m = ConstraintModel::from_bytes(model_bytes)?;
    let mut v = to_json(&m, bytes.len(), as_json);
    v["signature"] = match status {
        SignatureStatus::Unsigned => json!("none"),
        SignatureStatus::NotVerified(c) => {
            json!({"status": "not verified (no --key)", "counter": c})
        }
        SignatureStatus::Verified(c) => json!({"status": "verified", "counter": c}),
    };
    if as_json {
        return Ok(serde_json::to_string_pretty(&v).expect("JSON values serialise"));
    }
    let names: Vec<String> = m.state_names().map(escape).collect();
    let inputs: Vec<String> = m
        .inputs()
        .iter()
        .map(|&i| {
            names
                .get(i as usize)
                .map_or_else(|| format!("s[{i}]"), |n| n.to_string())
        })
        .collect();
    let shape: Vec<String> = (0..m.layer_count())
        .filter_map(|i| m.layer_shape(i))
        .map(|(i, o, a)| match a {
            Activation::Identity => format!("{i}→{o}"),
            Activation::LeakyRelu { slope } => format!("{i}→{o} LeakyReLU({slope})"),
        })
        .collect();
    let mut s = String::new();
    s += &format!(
        "format      .pucl v{} ({}), {} bytes\n",
        pucl_core::FORMAT_VERSION,
        kind(m.kind()),
        bytes.len()
    );
    s += &match status {
        SignatureStatus::Unsigned => "signature   none\n".to_string(),
        SignatureStatus::NotVerified(c) => format!(
            "signature   Ed25519, rollback counter {c}, NOT verified (give --key KEY.pub)\n"
        ),
        SignatureStatus::Verified(c) => {
            format!("signature   Ed25519, rollback counter {c}, verified\n")
        }
    };
    s += &format!("environment {} (seed {})\n", escape(m.env()), m.seed());
    s += &format!(
        "state       [{}] (dimension {})\n",
        names.join(", "),
        m.state_dim()
    );
    s += &format!("inputs      [{}]\n", inputs.join(", "));
    s += &format!("layers      {}\n", shape.join(", "));
    if m.kind() == ModelKind::Int8 {
        s += if m.has_short_multipliers() {
            "requantise  short multipliers and slopes (8 significant bits: 32-bit arithmetic on ARMv6-M)\n"
        } else {
            "requantise  full-width multipliers (an earlier encoder's; the same verdicts, slower on ARMv6-M)\n"
        };
    }
    s += &format!(
        "threshold   d = {} (logit {:.4})",
        m.threshold(),
        m.logit_threshold()
    );
    if let Some(t) = m.threshold_int() {
        s += &format!(", integer {t}");
    }
    s.push('\n');
    if let Some(b) = m.logit_error_bound() {
        s += &format!("error bound |logit_int8 − logit_f32| ≤ {b:.4} inside the calibrated box\n");
    }
    for (j, input) in inputs.iter().enumerate() {
        if let (Some((mean, scale)), Some((lo, hi))) = (m.normalisation(j), m.input_range(j)) {
            s += &format!(
                "input {input}     mean {mean:.4}, scale {scale:.4}, calibrated [{lo:.3}, {hi:.3}]\n"
            );
        }
    }
    s += &format!(
        "measured    float IoU {:.4}, int8 IoU {:.4}, float/int8 agreement {:.4}",
        m.float_iou(),
        m.quant_iou(),
        m.agreement()
    );
    s.push('\n');
    s += &verdict_line(m.verdict());
    Ok(s)
}

/// The `verdict` line of [`describe`]: how the file's verdict was made conservative (since format v4), e.g.
/// `verdict     conservative: 5 members, calibrated to keep 95.0 % of held-out demonstration states
/// feasible (measured 96.2 %), members disagree on 3.1 % of the box`, or `verdict     plain (one model)`.
/// Unknown (NaN) figures are said to be unknown.
pub fn verdict_line(v: VerdictInfo) -> String {
    if v.members == 0 {
        return "verdict     plain (one model)".to_string();
    }
    let pct = |x: f32| format!("{:.1} %", 100.0 * x);
    let members = if v.members == 1 { "member" } else { "members" };
    let held_out = match (v.calibration.is_nan(), v.held_out_feasible.is_nan()) {
        (false, false) => format!(
            "calibrated to keep {} of held-out demonstration states feasible (measured {})",
            pct(v.calibration),
            pct(v.held_out_feasible)
        ),
        (false, true) => format!(
            "calibrated to keep {} of held-out demonstration states feasible (not measured)",
            pct(v.calibration)
        ),
        (true, false) => format!(
            "calibration unknown, {} of held-out demonstration states feasible (measured)",
            pct(v.held_out_feasible)
        ),
        (true, true) => "calibration unknown".to_string(),
    };
    let spread = if v.spread.is_nan() {
        "member disagreement unknown".to_string()
    } else {
        format!("members disagree on {} of the box", pct(v.spread))
    };
    format!(
        "verdict     conservative: {} {members}, {held_out}, {spread}",
        v.members
    )
}

fn kind(k: ModelKind) -> &'static str {
    match k {
        ModelKind::Int8 => "int8",
        ModelKind::F32 => "f32",
    }
}

fn num(x: f32) -> Value {
    // JSON has no NaN/inf: unknown figures become null.
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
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
                    .map(|o| {
                        (0..l.in_dim())
                            .map(|i| num(l.stored_weight(o, i).unwrap_or(f32::NAN)))
                            .collect()
                    })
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
        "env": escape(m.env()),
        "seed": m.seed(),
        "state_dim": m.state_dim(),
        "state_names": m.state_names().map(escape).collect::<Vec<_>>(),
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
        "verdict": {
            "members": m.verdict().members,
            "calibration": num(m.verdict().calibration),
            "held_out_feasible": num(m.verdict().held_out_feasible),
            "spread": num(m.verdict().spread),
        },
        "layers": layers,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const CIRCLE: &[u8] = include_bytes!("../../core/tests/data/circle-handmade.pucl");

    #[test]
    fn describes_the_handmade_model() {
        let bytes = CIRCLE;
        let text = describe(bytes, false, None).unwrap();
        assert!(
            text.contains("point-circle")
                && text.contains("int8")
                && text.contains("signature   none"),
            "{text}"
        );
        let v: Value = serde_json::from_str(&describe(bytes, true, None).unwrap()).unwrap();
        assert_eq!(v["kind"], "int8");
        let layers = v["layers"].as_array().unwrap();
        assert_eq!(layers.last().unwrap()["out"], 1);
        assert!(layers[0]["weights"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|row| row.as_array().unwrap().iter())
            .all(|w| w.as_f64().unwrap().abs() <= 127.0));
        assert!(describe(&bytes[..bytes.len() - 1], false, None).is_err());
        assert!(text.ends_with("\nverdict     plain (one model)"), "{text}");
        assert_eq!(v["verdict"]["members"], 0);
        assert!(v["verdict"]["calibration"].is_null() && v["verdict"]["spread"].is_null());
    }

    #[test]
    fn verdict_records_are_described() {
        let v = |members, calibration, held_out_feasible, spread| VerdictInfo {
            members,
            calibration,
            held_out_feasible,
            spread,
        };
        assert_eq!(
            verdict_line(v(5, 0.95, 0.962, 0.031)),
            "verdict     conservative: 5 members, calibrated to keep 95.0 % of held-out demonstration \
             states feasible (measured 96.2 %), members disagree on 3.1 % of the box"
        );
        assert_eq!(
            verdict_line(v(1, f32::NAN, f32::NAN, f32::NAN)),
            "verdict     conservative: 1 member, calibration unknown, member disagreement unknown"
        );
        assert_eq!(
            verdict_line(v(3, 0.9, f32::NAN, 0.0)),
            "verdict     conservative: 3 members, calibrated to keep 90.0 % of held-out demonstration \
             states feasible (not measured), members disagree on 0.0 % of the box"
        );
        assert_eq!(
            verdict_line(v(2, f32::NAN, 1.0, f32::NAN)),
            "verdict     conservative: 2 members, calibration unknown, 100.0 % of held-out \
             demonstration states feasible (measured), member disagreement unknown"
        );
        assert_eq!(
            verdict_line(VerdictInfo::PLAIN),
            "verdict     plain (one model)"
        );
        // Through a file: the text line and the JSON record.
        let meta = pucl_core::Metadata {
            verdict: v(5, 0.95, 0.962, 0.031),
            ..pucl_core::Metadata::new("e", &[], 1)
        };
        let file = identity_file(1, &meta);
        let text = describe(&file, false, None).unwrap();
        assert!(text.ends_with(&verdict_line(meta.verdict)), "{text}");
        let j: Value = serde_json::from_str(&describe(&file, true, None).unwrap()).unwrap();
        assert_eq!(j["verdict"]["members"], 5);
        assert!((j["verdict"]["spread"].as_f64().unwrap() - 0.031).abs() < 1e-6);
    }

    /// An f32 file of the 1 → 1 identity network on state entry 0, with `meta`.
    fn identity_file(state_dim: usize, meta: &pucl_core::Metadata<'_>) -> Vec<u8> {
        let layers = [pucl_core::FloatLayer {
            in_dim: 1,
            out_dim: 1,
            weights: &[1.0],
            layout: pucl_core::WeightLayout::OutIn,
            bias: &[0.0],
            activation: Activation::Identity,
        }];
        let spec = pucl_core::FloatModelSpec {
            state_dim,
            inputs: &[0],
            mean: &[0.0],
            scale: &[1.0],
            layers: &layers,
            threshold: 0.5,
        };
        let mut buf = vec![0u8; pucl_core::encoded_len_bound(&spec, meta)];
        let n = pucl_core::encode_f32(&spec, meta, &mut buf).unwrap();
        buf.truncate(n);
        buf
    }

    #[test]
    fn names_are_escaped() {
        assert_eq!(escape("x\u{1b}[2J\u{7}y"), "x\\u{1b}[2J\\u{7}y");
        assert_eq!(escape("a\u{9b}b\u{202e}c\\d"), "a\\u{9b}b\\u{202e}c\\\\d");
        assert_eq!(escape("ψ θ, x_dot"), "ψ θ, x_dot");
        // A model whose environment and state names hold escape sequences.
        let names = ["x\u{1b}]0;owned\u{7}", "y", "\u{202e}psi"];
        let meta = pucl_core::Metadata::new("env\u{1b}[31m", &names, 1);
        let file = identity_file(3, &meta);
        for json in [false, true] {
            let text = describe(&file, json, None).unwrap();
            assert!(
                !text
                    .chars()
                    .any(|c| c == '\u{1b}' || c == '\u{7}' || c == '\u{202e}'),
                "{text}"
            );
        }
        let text = describe(&file, false, None).unwrap();
        assert!(
            text.contains("env\\u{1b}[31m") && text.contains("\\u{202e}psi"),
            "{text}"
        );
    }

    #[test]
    fn signatures_are_reported_and_verified() {
        use ed25519_dalek::SigningKey;
        let key = SigningKey::from_bytes(&[9u8; 32]);
        let pk = key.verifying_key().to_bytes();
        let signed = crate::sign::sign_bytes(CIRCLE, 3, &key).unwrap();
        let text = describe(&signed, false, None).unwrap();
        assert!(text.contains("rollback counter 3, NOT verified"), "{text}");
        let text = describe(&signed, false, Some(&pk)).unwrap();
        assert!(text.contains("rollback counter 3, verified"), "{text}");
        let other = SigningKey::from_bytes(&[8u8; 32])
            .verifying_key()
            .to_bytes();
        assert_eq!(
            describe(&signed, false, Some(&other)).err(),
            Some(ModelError::BadSignature)
        );
        assert_eq!(
            describe(CIRCLE, false, Some(&pk)).err(),
            Some(ModelError::Unsigned)
        );
        let mut bad = signed.clone();
        bad[20] ^= 1;
        assert!(describe(&bad, false, Some(&pk)).is_err());
    }
}
