//! A moving average of the weights (Polyak averaging, as timm's `ModelEmaV2`): after every
//! optimiser step `ā ← d_t·ā + (1 − d_t)·w` for every parameter and batch-norm running
//! statistic, with timm's warm-up `d_t = min(d, (1 + t)/(10 + t))` at step `t`, so the
//! first steps' random weights fade at once.
//!
//! Why: on the default world of many runs the held-out mIoU of the last step's weights
//! swings by up to ±5 points from one epoch to the next, even at a small learning rate
//! (docs/BENCHMARKS.md, "Training that generalises"), so which epoch a run happens to end on
//! decides its figure. The average is a point in the middle of the last few hundred steps'
//! trajectory. It is what training validates, exports and checkpoints (`average-EEE.bpk`);
//! the optimiser keeps stepping the raw weights.

use std::collections::HashMap;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::tensor::Tensor;

use super::model::SurfaceNet;

/// The running average of a model's weights (validation mode, no autodiff).
pub struct WeightAverage {
    decay: f64,
    model: Option<SurfaceNet>,
}

impl WeightAverage {
    /// An empty average with decay `d` (0 < d < 1).
    pub fn new(decay: f64) -> Self {
        WeightAverage { decay, model: None }
    }

    /// An average continued from `model` (a checkpoint).
    pub fn resumed(decay: f64, model: SurfaceNet) -> Self {
        WeightAverage {
            decay,
            model: Some(model),
        }
    }

    /// The decay at step `step` (0-based), with the warm-up.
    pub fn decay_at(&self, step: usize) -> f64 {
        let t = step as f64;
        self.decay.min((1.0 + t) / (10.0 + t))
    }

    /// Folds in the weights after step `step`.
    pub fn update(&mut self, weights: &SurfaceNet, step: usize) {
        let current = weights.valid();
        let keep = self.decay_at(step);
        self.model = Some(match self.model.take() {
            None => current,
            Some(average) => {
                let mut collect = Collect(HashMap::new());
                current.visit(&mut collect);
                average.map(&mut Blend {
                    current: collect.0,
                    keep: keep as f32,
                })
            }
        });
    }

    /// The average so far (None before the first update).
    pub fn model(&self) -> Option<&SurfaceNet> {
        self.model.as_ref()
    }
}

/// Every float tensor of a module (parameters and running statistics), flattened, by id.
struct Collect(HashMap<ParamId, Tensor<1>>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let value = param.val();
        let n = value.shape().num_elements();
        self.0.insert(param.id, value.reshape([n]));
    }
}

/// `keep · average + (1 − keep) · current`, tensor by tensor.
struct Blend {
    current: HashMap<ParamId, Tensor<1>>,
    keep: f32,
}

impl ModuleMapper for Blend {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let Some(current) = self.current.remove(&param.id) else {
            return param;
        };
        let keep = self.keep;
        param.map(|average| {
            let shape = average.shape();
            average.mul_scalar(keep) + current.reshape(shape).mul_scalar(1.0 - keep)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segment::config::ModelConfig;
    use burn::tensor::{Device, TensorData};

    fn floats(model: &SurfaceNet) -> Vec<f32> {
        let mut collect = Collect(HashMap::new());
        model.visit(&mut collect);
        let mut ids: Vec<_> = collect.0.keys().copied().collect();
        ids.sort();
        ids.iter()
            .flat_map(|id| {
                collect.0[id]
                    .clone()
                    .into_data()
                    .try_to_vec::<f32>()
                    .expect("f32")
            })
            .collect()
    }

    /// The same network (same parameter ids) with every float tensor set to `value`.
    fn filled(model: &SurfaceNet, value: f32) -> SurfaceNet {
        struct Fill(f32);
        impl ModuleMapper for Fill {
            fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
                let v = self.0;
                p.map(|t| {
                    let shape = t.shape();
                    let n = shape.num_elements();
                    Tensor::<1>::from_data(TensorData::new(vec![v; n], [n]), &t.device())
                        .reshape(shape)
                })
            }
        }
        model.clone().map(&mut Fill(value))
    }

    #[test]
    fn the_average_blends_every_tensor_with_the_warm_up_decay() {
        let device = Device::flex();
        let cfg = ModelConfig {
            width: 4,
            depth: 1,
            aspp_rates: vec![2],
            aspp_channels: 4,
            skip_channels: 4,
            decoder_channels: 4,
            ..ModelConfig::default()
        };
        let net = SurfaceNet::new(&cfg, &device);
        let mut average = WeightAverage::new(0.9);
        assert!(average.model().is_none());
        average.update(&filled(&net, 1.0), 0);
        // Step 1: d = min(0.9, 2/11); step 20: d = min(0.9, 21/30) = 0.7; step 200: 0.9.
        let d1 = 2.0 / 11.0;
        assert!((average.decay_at(1) - d1).abs() < 1e-12);
        assert!((average.decay_at(20) - 0.7).abs() < 1e-12);
        assert_eq!(average.decay_at(200), 0.9);
        average.update(&filled(&net, 3.0), 1);
        let want = (d1 * 1.0 + (1.0 - d1) * 3.0) as f32;
        let got = floats(average.model().expect("average"));
        assert!(!got.is_empty());
        assert!(
            got.iter().all(|v| (v - want).abs() < 1e-5),
            "every parameter and running statistic is blended: want {want}, got {:?}",
            &got[..4]
        );
    }
}
