//! The benchmark's peer: the same f32 network as a burn 0.22 (flex backend) forward pass, its weights
//! read from the `.pucl` file, ending in the verdict `logit > logit(d)`.

use super::GRID;
use burn::module::Param;
use burn::nn::Linear;
use burn::tensor::{activation, Device, Tensor, TensorData};
use criterion::{Criterion, Throughput};
use pucl_core::{Channel, ConstraintModel};
use std::hint::black_box;

/// The f32 model as a burn network: normalisation, then `Linear` layers with the stored weights and
/// biases, LeakyReLU between them.
struct BurnMlp {
    inputs: Vec<usize>,
    norm: Vec<(f32, f32)>,
    layers: Vec<(Linear, f32)>,
    threshold: f32,
    device: Device,
}

impl BurnMlp {
    fn new(model: &ConstraintModel<'_>) -> Self {
        let device = Device::flex();
        let layers = (0..model.layer_count())
            .map(|l| {
                let layer = model.layer(l).expect("layer");
                let (n, m) = (layer.in_dim(), layer.out_dim());
                // burn stores the weight as [d_input, d_output].
                let mut w = vec![0.0f32; n * m];
                for i in 0..n {
                    for o in 0..m {
                        w[i * m + o] = layer.stored_weight(o, i).expect("weight");
                    }
                }
                let b: Vec<f32> = (0..m)
                    .map(|o| match layer.channel(o) {
                        Some(Channel::F32 { bias }) => bias,
                        _ => panic!("an f32 model"),
                    })
                    .collect();
                let linear = Linear {
                    weight: Param::from_data(TensorData::new(w, [n, m]), &device),
                    bias: Some(Param::from_data(TensorData::new(b, [m]), &device)),
                };
                (linear, layer.activation().negative_slope())
            })
            .collect();
        BurnMlp {
            inputs: model.inputs().iter().map(|&i| i as usize).collect(),
            norm: (0..model.inputs().len())
                .map(|j| model.normalisation(j).expect("normalisation"))
                .collect(),
            layers,
            threshold: model.logit_threshold(),
            device,
        }
    }

    /// The verdicts of `states` (row-major, `dim` entries each) from one batched forward pass.
    fn verdicts(&self, states: &[f32], dim: usize) -> Vec<bool> {
        let n = states.len() / dim;
        let mut x = Vec::with_capacity(n * self.inputs.len());
        for s in states.chunks_exact(dim) {
            for (&i, &(mean, scale)) in self.inputs.iter().zip(&self.norm) {
                x.push((s[i] - mean) * scale);
            }
        }
        let mut h =
            Tensor::<2>::from_data(TensorData::new(x, [n, self.inputs.len()]), &self.device);
        let last = self.layers.len() - 1;
        for (k, (layer, slope)) in self.layers.iter().enumerate() {
            h = layer.forward(h);
            if k < last {
                h = activation::leaky_relu(h, f64::from(*slope));
            }
        }
        let logits = h.into_data().try_into_vec::<f32>().expect("f32");
        logits.iter().map(|&l| l > self.threshold).collect()
    }
}

/// The burn forward of the f32 model `bytes` (Point-Obstacle's), one state and the grid, after checking
/// that it gives pucl's verdicts.
pub(crate) fn forward(c: &mut Criterion, bytes: &[u8], states: &[[f32; 3]], grid: &[f32]) {
    let model = ConstraintModel::from_bytes(bytes).expect("loads");
    let mlp = BurnMlp::new(&model);
    // The burn network gives the pucl f32 verdicts (up to f32 summation order near the threshold).
    let flat: Vec<f32> = states.iter().flatten().copied().collect();
    let agree = mlp
        .verdicts(&flat, 3)
        .iter()
        .zip(states)
        .filter(|(v, s)| **v == model.is_feasible(&s[..]))
        .count();
    assert!(
        agree + 2 >= states.len(),
        "burn and pucl disagree on {} states",
        states.len() - agree
    );
    let mut k = 0usize;
    c.bench_function("burn flex forward f32 point-obstacle one state", |b| {
        b.iter(|| {
            k = (k + 1) & 1023;
            black_box(mlp.verdicts(black_box(&states[k][..]), 3))
        })
    });
    let mut g = c.benchmark_group("burn flex forward batch");
    g.throughput(Throughput::Elements((GRID * GRID) as u64));
    g.bench_function(format!("f32 point-obstacle grid {}", GRID * GRID), |b| {
        b.iter(|| black_box(mlp.verdicts(black_box(grid), 3)))
    });
    g.finish();
}
