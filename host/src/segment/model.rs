//! The DeepLabv3+-style surface network (Chen et al. 2018), scaled down for CPU training.
//!
//! ```text
//! input 3×H×W
//!  stem   conv3×3/2 (w)                         H/2
//!  down1  conv3×3/2 (2w), conv3×3 (2w)  ─────── H/4  low-level (skip) features
//!  down2  conv3×3/2 (4w)                        H/8
//!  atrous `depth` residual blocks, conv3×3 dilation 2, 4, 8, … (4w)   (output stride 8)
//!  ASPP   1×1 | 3×3 d=r₁ | 3×3 d=r₂ | … | image pooling → concat → 1×1 (a)
//!  decoder  ↑2 bilinear ⊕ 1×1(skip → s) → conv3×3 (d) → conv3×3 (d) → 1×1 (4)  H/4
//!  ↑4 bilinear to H×W logits (train-id order)
//! ```
//!
//! Every upsampling is bilinear with half-pixel centres ([`Upsampling::HalfPixel`]): aligned
//! corners, burn's default and every model's before session 17, shift the stride-8 features
//! by up to 7 px towards the bottom-right (the sidecar says which a model uses).
//!
//! Every conv is followed by batch norm and ReLU except the classifier and the image-pooling
//! branch (one pixel per image: batch statistics there would be degenerate). Every
//! operation is one that `burn-onnx`'s exporter lowers (Conv, BatchNormalization, Relu,
//! Resize, GlobalAveragePool, Concat, Add).
//!
//! Default ([`ModelConfig::default`]): width 16, depth 2, ASPP rates [3, 6], ASPP/decoder
//! 48 channels, skip 16 channels: **302,756 parameters** (a test checks the count); at
//! 160×120 about 0.13 GMAC per image forward.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::module::{adaptive_avg_pool2d, interpolate};
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
use burn::tensor::{Device, Tensor};

use super::config::{ModelConfig, Upsampling};

/// conv → batch norm → ReLU.
#[derive(Module, Debug)]
pub struct ConvBnRelu {
    conv: Conv2d,
    bn: BatchNorm,
}

impl ConvBnRelu {
    fn new(
        cin: usize,
        cout: usize,
        kernel: usize,
        stride: usize,
        dilation: usize,
        device: &Device,
    ) -> Self {
        let pad = dilation * (kernel / 2);
        let conv = Conv2dConfig::new([cin, cout], [kernel, kernel])
            .with_stride([stride, stride])
            .with_dilation([dilation, dilation])
            .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
            .with_bias(false)
            .init(device);
        ConvBnRelu {
            conv,
            bn: BatchNormConfig::new(cout).init(device),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        relu(self.bn.forward(self.conv.forward(x)))
    }
}

/// Residual atrous block: `relu(x + bn(conv_d(relu(bn(conv_d(x))))))`.
#[derive(Module, Debug)]
pub struct AtrousBlock {
    a: ConvBnRelu,
    conv: Conv2d,
    bn: BatchNorm,
}

impl AtrousBlock {
    fn new(ch: usize, dilation: usize, device: &Device) -> Self {
        AtrousBlock {
            a: ConvBnRelu::new(ch, ch, 3, 1, dilation, device),
            conv: Conv2dConfig::new([ch, ch], [3, 3])
                .with_dilation([dilation, dilation])
                .with_padding(PaddingConfig2d::Explicit(
                    dilation, dilation, dilation, dilation,
                ))
                .with_bias(false)
                .init(device),
            bn: BatchNormConfig::new(ch).init(device),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = self
            .bn
            .forward(self.conv.forward(self.a.forward(x.clone())));
        relu(x + y)
    }
}

/// The network. Build with [`SurfaceNet::new`].
#[derive(Module, Debug)]
pub struct SurfaceNet {
    stem: ConvBnRelu,
    down1a: ConvBnRelu,
    down1b: ConvBnRelu,
    down2: ConvBnRelu,
    blocks: Vec<AtrousBlock>,
    aspp: Vec<ConvBnRelu>,
    aspp_pool: Conv2d,
    aspp_project: ConvBnRelu,
    skip: ConvBnRelu,
    dec1: ConvBnRelu,
    dec2: ConvBnRelu,
    classifier: Conv2d,
    /// Not a parameter: how [`bilinear`] maps coordinates (recorded in the sidecar).
    #[module(skip)]
    upsampling: Upsampling,
}

fn bilinear(x: Tensor<4>, size: [usize; 2], upsampling: Upsampling) -> Tensor<4> {
    interpolate(
        x,
        InterpolateOptions::new(InterpolateMode::Bilinear)
            .with_align_corners(upsampling == Upsampling::AlignCorners)
            .with_output_size(size),
    )
}

impl SurfaceNet {
    pub fn new(config: &ModelConfig, device: &Device) -> Self {
        let w = config.width;
        let c4 = 4 * w;
        let a = config.aspp_channels;
        let blocks = (0..config.depth)
            .map(|i| AtrousBlock::new(c4, 2usize << (i % 3), device))
            .collect();
        let mut aspp = vec![ConvBnRelu::new(c4, a, 1, 1, 1, device)];
        for &rate in &config.aspp_rates {
            aspp.push(ConvBnRelu::new(c4, a, 3, 1, rate, device));
        }
        let branches = aspp.len() + 1;
        SurfaceNet {
            stem: ConvBnRelu::new(3, w, 3, 2, 1, device),
            down1a: ConvBnRelu::new(w, 2 * w, 3, 2, 1, device),
            down1b: ConvBnRelu::new(2 * w, 2 * w, 3, 1, 1, device),
            down2: ConvBnRelu::new(2 * w, c4, 3, 2, 1, device),
            blocks,
            aspp,
            aspp_pool: Conv2dConfig::new([c4, a], [1, 1]).init(device),
            aspp_project: ConvBnRelu::new(branches * a, a, 1, 1, 1, device),
            skip: ConvBnRelu::new(2 * w, config.skip_channels, 1, 1, 1, device),
            dec1: ConvBnRelu::new(
                a + config.skip_channels,
                config.decoder_channels,
                3,
                1,
                1,
                device,
            ),
            dec2: ConvBnRelu::new(
                config.decoder_channels,
                config.decoder_channels,
                3,
                1,
                1,
                device,
            ),
            classifier: Conv2dConfig::new(
                [
                    config.decoder_channels,
                    trackletmapper_core::classes::NUM_CLASSES,
                ],
                [1, 1],
            )
            .init(device),
            upsampling: config.upsampling,
        }
    }

    /// `x`: N×3×H×W normalised RGB → N×4×H×W logits.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [_, _, h, w] = x.dims();
        let x = self.stem.forward(x);
        let low = self.down1b.forward(self.down1a.forward(x));
        let [_, _, lh, lw] = low.dims();
        let mut f = self.down2.forward(low.clone());
        for block in &self.blocks {
            f = block.forward(f);
        }
        let [_, _, fh, fw] = f.dims();
        let mut branches: Vec<Tensor<4>> = self.aspp.iter().map(|b| b.forward(f.clone())).collect();
        let pooled = relu(self.aspp_pool.forward(adaptive_avg_pool2d(f, [1, 1])));
        branches.push(bilinear(pooled, [fh, fw], self.upsampling));
        let f = self.aspp_project.forward(Tensor::cat(branches, 1));
        let up = bilinear(f, [lh, lw], self.upsampling);
        let d = Tensor::cat(vec![up, self.skip.forward(low)], 1);
        let d = self.dec2.forward(self.dec1.forward(d));
        bilinear(self.classifier.forward(d), [h, w], self.upsampling)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_parameter_count_and_shapes() {
        let device = Device::flex();
        let config = ModelConfig::default();
        let net = SurfaceNet::new(&config, &device);
        // Documented in the module docs and docs/BENCHMARKS.md.
        assert_eq!(net.num_params(), 302_756);
        let y = net.valid().forward(Tensor::zeros([2, 3, 60, 80], &device));
        assert_eq!(y.dims(), [2, 4, 60, 80]);
        // Odd sizes survive the strides.
        let y = net.valid().forward(Tensor::zeros([1, 3, 37, 51], &device));
        assert_eq!(y.dims(), [1, 4, 37, 51]);
    }
}
