//! GELU, forward and backward, as the model computes it on the CPU backend (burn-flex with the
//! workspace's patch, third_party/burn-flex/PATCH.md): within a few f32 ulps of the exact
//! function and of its derivative everywhere the model's activations can land.
use burn::tensor::activation::gelu;
use burn::tensor::{Device, Tensor, TensorData};

fn exact(x: f64) -> (f64, f64) {
    let cdf = 0.5 * (1.0 + libm::erf(x / core::f64::consts::SQRT_2));
    let pdf = (-0.5 * x * x).exp() / (2.0 * core::f64::consts::PI).sqrt();
    (x * cdf, cdf + x * pdf)
}

#[test]
fn gelu_and_its_gradient_match_the_exact_function() {
    // Every 1/4096 on [-12, 12], and the values around where erf saturates in f32.
    let mut xs: Vec<f32> = (-12 * 4096..=12 * 4096).map(|i| i as f32 / 4096.0).collect();
    xs.extend([-5.544, -5.5437, 5.5437, 5.544, 1e-30, -1e-30, 0.0]);
    let n = xs.len();
    let device = Device::flex().autodiff();
    let x = Tensor::<1>::from_data(TensorData::new(xs.clone(), [n]), &device).require_grad();
    let y = gelu(x.clone());
    let grads = y.clone().sum().backward();
    let dy = x.grad(&grads).expect("a gradient").into_data().try_to_vec::<f32>().expect("f32");
    let y = y.into_data().try_to_vec::<f32>().expect("f32");
    for ((&x, &y), &dy) in xs.iter().zip(&y).zip(&dy) {
        let (ey, edy) = exact(x as f64);
        assert!((y as f64 - ey).abs() <= 3e-7 * (x.abs() as f64).max(1.0), "gelu({x}) = {y}, exact {ey}");
        assert!((dy as f64 - edy).abs() <= 3e-7, "gelu'({x}) = {dy}, exact {edy}");
    }
    // Far into the tails: the identity above, zero below (no NaN from the Gaussian's underflow).
    let tails = Tensor::<1>::from_data(TensorData::new(vec![-200.0f32, -30.0, 30.0, 200.0], [4]), &device).require_grad();
    let out = gelu(tails.clone());
    let g = tails.grad(&out.clone().sum().backward()).expect("a gradient").into_data().try_to_vec::<f32>().expect("f32");
    assert_eq!(out.into_data().try_to_vec::<f32>().expect("f32"), vec![0.0, 0.0, 30.0, 200.0]);
    assert_eq!(g, vec![0.0, 0.0, 1.0, 1.0]);
}
