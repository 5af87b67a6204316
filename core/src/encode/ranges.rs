//! Interval propagation through the exact float MLP: the range of every pre-activation over the
//! calibrated input box, which the int8 quantiser sizes its activation scales and error bound with.

use super::spec::FloatModelSpec;
use crate::format::{MAX_INPUTS, MAX_LAYERS, MAX_WIDTH};

/// Number of sub-boxes the calibrated box is split into for interval propagation (per input:
/// `⌊SUB_BOXES^(1/n_in)⌋` slices, at least 1).
const SUB_BOXES: f64 = 4096.0;

/// Union over a grid of sub-boxes of the normalised input box of the interval of every pre-activation
/// of the exact float MLP. Splitting the box makes interval arithmetic much tighter than propagating
/// the whole box at once, while still containing every reachable value.
pub(super) fn pre_activation_ranges(
    spec: &FloatModelSpec<'_>,
    lo: &[f64; MAX_WIDTH],
    hi: &[f64; MAX_WIDTH],
    pre: &mut [[(f64, f64); MAX_WIDTH]; MAX_LAYERS],
) {
    let n_in = spec.inputs.len();
    let per_dim = (libm::floor(libm::pow(SUB_BOXES, 1.0 / n_in as f64) + 1e-9) as usize).max(1);
    let mut counter = [0usize; MAX_INPUTS];
    loop {
        let mut a_lo = [0f64; MAX_WIDTH];
        let mut a_hi = [0f64; MAX_WIDTH];
        for j in 0..n_in {
            let width = (hi[j] - lo[j]) / per_dim as f64;
            a_lo[j] = lo[j] + width * counter[j] as f64;
            a_hi[j] = if counter[j] + 1 == per_dim {
                hi[j]
            } else {
                lo[j] + width * (counter[j] + 1) as f64
            };
        }
        for (k, l) in spec.layers.iter().enumerate() {
            let mut z_lo = [0f64; MAX_WIDTH];
            let mut z_hi = [0f64; MAX_WIDTH];
            for o in 0..l.out_dim {
                let (mut zl, mut zh) = (l.bias(o) as f64, l.bias(o) as f64);
                for i in 0..l.in_dim {
                    let wf = l.weight(o, i) as f64;
                    let (p, q) = (wf * a_lo[i], wf * a_hi[i]);
                    zl += p.min(q);
                    zh += p.max(q);
                }
                z_lo[o] = zl;
                z_hi[o] = zh;
                pre[k][o].0 = pre[k][o].0.min(zl);
                pre[k][o].1 = pre[k][o].1.max(zh);
            }
            let slope = l.activation.negative_slope() as f64;
            let act = |z: f64| if z >= 0.0 { z } else { z * slope };
            for o in 0..l.out_dim {
                a_lo[o] = act(z_lo[o]);
                a_hi[o] = act(z_hi[o]);
            }
        }
        // Next sub-box (mixed-radix counter).
        let mut j = 0;
        loop {
            if j == n_in {
                return;
            }
            counter[j] += 1;
            if counter[j] < per_dim {
                break;
            }
            counter[j] = 0;
            j += 1;
        }
    }
}
