//! dm_control's reward shaping (`dm_control.utils.rewards.tolerance`), re-implemented from its
//! definition: 1 inside `[lower, upper]`; outside, with a margin, a sigmoid of the distance to the
//! nearest bound in units of the margin that is 1 at distance 0 and `value_at_margin` at distance 1.

/// The sigmoids the suite's twelve tasks use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sigmoid {
    /// `exp(−½ (d·s)²)` with `s = √(−2 ln v)`.
    Gaussian,
    /// `1 − d·(1 − v)` while that is positive (`|d·(1 − v)| < 1`), else 0.
    Linear,
    /// `1 − (d·√(1 − v))²` while `|d·√(1 − v)| < 1`, else 0.
    Quadratic,
}

/// The shaping's parameters; `Tolerance::default()` is dm_control's default call
/// (bounds (0, 0), margin 0, gaussian, value at margin 0.1).
#[derive(Debug, Clone, Copy)]
pub struct Tolerance {
    pub bounds: (f64, f64),
    pub margin: f64,
    pub sigmoid: Sigmoid,
    pub value_at_margin: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Tolerance {
            bounds: (0.0, 0.0),
            margin: 0.0,
            sigmoid: Sigmoid::Gaussian,
            value_at_margin: 0.1,
        }
    }
}

impl Tolerance {
    pub fn bounds(lower: f64, upper: f64) -> Self {
        Tolerance {
            bounds: (lower, upper),
            ..Tolerance::default()
        }
    }

    pub fn margin(self, margin: f64) -> Self {
        Tolerance { margin, ..self }
    }

    pub fn sigmoid(self, sigmoid: Sigmoid, value_at_margin: f64) -> Self {
        Tolerance {
            sigmoid,
            value_at_margin,
            ..self
        }
    }

    pub fn of(&self, x: f64) -> f64 {
        let (lower, upper) = self.bounds;
        if lower <= x && x <= upper {
            return 1.0;
        }
        if self.margin == 0.0 {
            return 0.0;
        }
        let d = if x < lower { lower - x } else { x - upper } / self.margin;
        let v = self.value_at_margin;
        match self.sigmoid {
            Sigmoid::Gaussian => {
                let scaled = d * (-2.0 * v.ln()).sqrt();
                (-0.5 * (scaled * scaled)).exp()
            }
            Sigmoid::Linear => {
                let scaled = d * (1.0 - v);
                if scaled.abs() < 1.0 {
                    1.0 - scaled
                } else {
                    0.0
                }
            }
            Sigmoid::Quadratic => {
                let scaled = d * (1.0 - v).sqrt();
                if scaled.abs() < 1.0 {
                    1.0 - scaled * scaled
                } else {
                    0.0
                }
            }
        }
    }
}

/// `small_control` of cartpole, hopper and point_mass: `(4 + mean_i tol(ctrl_i)) / 5`, with a
/// quadratic tolerance of margin 1 that is 0 at the margin (so 1 at zero control, 0.8 at ±1).
pub fn small_control(ctrl: &[f64]) -> f64 {
    let tolerance = Tolerance::default()
        .margin(1.0)
        .sigmoid(Sigmoid::Quadratic, 0.0);
    let mean = ctrl.iter().map(|&c| tolerance.of(c)).sum::<f64>() / ctrl.len() as f64;
    (4.0 + mean) / 5.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inside_the_bounds_is_one_and_outside_without_margin_is_zero() {
        let t = Tolerance::bounds(-1.0, 2.0);
        assert_eq!(t.of(-1.0), 1.0);
        assert_eq!(t.of(2.0), 1.0);
        assert_eq!(t.of(2.0 + 1e-12), 0.0);
    }

    #[test]
    fn each_sigmoid_is_value_at_margin_at_distance_one() {
        for (sigmoid, v) in [
            (Sigmoid::Gaussian, 0.1),
            (Sigmoid::Linear, 0.5),
            (Sigmoid::Quadratic, 0.3),
        ] {
            let t = Tolerance::bounds(0.0, 1.0).margin(2.0).sigmoid(sigmoid, v);
            assert!((t.of(3.0) - v).abs() < 1e-12, "{sigmoid:?}");
            assert!((t.of(-2.0) - v).abs() < 1e-12, "{sigmoid:?}");
        }
        // Linear and quadratic reach 0 and stay there.
        let linear = Tolerance::bounds(10.0, f64::INFINITY)
            .margin(10.0)
            .sigmoid(Sigmoid::Linear, 0.0);
        assert!((linear.of(4.0) - 0.4).abs() < 1e-12);
        assert_eq!(linear.of(-3.0), 0.0);
    }

    #[test]
    fn small_control_is_one_at_rest_and_four_fifths_at_full_control() {
        assert_eq!(small_control(&[0.0, 0.0]), 1.0);
        assert!((small_control(&[1.0]) - 0.8).abs() < 1e-15);
        assert!((small_control(&[0.5, -1.0]) - (4.0 + (0.75 + 0.0) / 2.0) / 5.0).abs() < 1e-15);
    }
}
