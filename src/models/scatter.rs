//! Scatter-sums and scatter-copies into fresh tensors.
//!
//! `Tensor::zeros(..).index_add(..)` first copies the zeros (out-of-place ops clone their input);
//! writing in place into a fresh tensor saves that pass over memory, and autograd handles it the same.

use tch::Tensor;

/// out = 0 of `shape`, then out[index[i]] += source[i] along `dim`.
pub fn sum_into(shape: &[i64], dim: i64, index: &Tensor, source: &Tensor) -> Tensor {
    let mut out = Tensor::zeros(shape, (source.kind(), source.device()));
    let _ = out.index_add_(dim, index, source);
    out
}

/// out = `fill` of `shape`, then out[index[i]] = source[i] along `dim`.
pub fn place_into(fill: f64, shape: &[i64], dim: i64, index: &Tensor, source: &Tensor) -> Tensor {
    let mut out = Tensor::full(shape, fill, (source.kind(), source.device()));
    let _ = out.index_copy_(dim, index, source);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scatters_and_their_gradients() {
        let source = Tensor::from_slice(&[1.0f32, 2.0, 3.0]).set_requires_grad(true);
        let index = Tensor::from_slice(&[2i64, 0, 2]);
        let sum = sum_into(&[3], 0, &index, &source);
        assert_eq!(Vec::<f32>::try_from(&sum).unwrap(), [2.0, 0.0, 4.0]);
        (&sum * Tensor::from_slice(&[10.0f32, 20.0, 30.0]))
            .sum(tch::Kind::Float)
            .backward();
        assert_eq!(
            Vec::<f32>::try_from(source.grad()).unwrap(),
            [30.0, 10.0, 30.0]
        );
        let placed = place_into(
            -1.0,
            &[4],
            0,
            &Tensor::from_slice(&[3i64, 1]),
            &source.narrow(0, 0, 2),
        );
        assert_eq!(
            Vec::<f32>::try_from(&placed).unwrap(),
            [-1.0, 2.0, -1.0, 1.0]
        );
    }
}
