//! Transforms: a component's raw value x (a molecular weight, a logP, a similarity) mapped to the
//! value the objective combines, usually in [0, 1]. The sigmoid family is REINVENT 4's, written with
//! the same parameters (`low`, `high`, `k`), so that a scoring file carries over.

use serde::{Deserialize, Serialize};

/// One transform; in TOML an inline table with its `kind`, e.g.
/// `transform = { kind = "sigmoid", low = 200, high = 500 }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Transform {
    /// Rising: 1 / (1 + 10^(k · ((high + low) / 2 − x) · 10 / (high − low))). With the default
    /// k = 0.25 the value is 0.053 at `low`, 1/2 half-way and 0.947 at `high`.
    Sigmoid {
        low: f64,
        high: f64,
        #[serde(default = "default_k")]
        k: f64,
    },
    /// Falling: 1 / (1 + 10^(k · (x − (high + low) / 2) · 10 / (high − low))), the mirror image of
    /// `sigmoid`: 0.947 at `low`, 0.053 at `high`.
    ReverseSigmoid {
        low: f64,
        high: f64,
        #[serde(default = "default_k")]
        k: f64,
    },
    /// A window: near 1 on [low, high], rising over [low − width, low] and falling over
    /// [high, high + width]: sigmoid(x; low − width, low, k) · reverse_sigmoid(x; high, high + width, k).
    DoubleSigmoid {
        low: f64,
        high: f64,
        width: f64,
        #[serde(default = "default_k")]
        k: f64,
    },
    /// 1 where low ≤ x ≤ high, else 0; either bound may be left out (no bound on that side).
    Step {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        low: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        high: Option<f64>,
    },
    /// Linear clamp: clamp((x − low) / (high − low), 0, 1): 0 at `low`, 1 at `high`. With
    /// low > high it falls, e.g. `{ low = 10, high = 1 }` maps an SA score to (10 − x) / 9.
    Linear { low: f64, high: f64 },
}

/// REINVENT 4's default steepness of its sigmoids.
fn default_k() -> f64 {
    0.25
}

impl Transform {
    /// Why the parameters make no transform (a bound not finite, an empty interval), in words that
    /// name the key.
    pub fn check(&self) -> Result<(), String> {
        let finite = |key: &str, v: f64| {
            v.is_finite()
                .then_some(())
                .ok_or_else(|| format!("`{key}` must be a finite number, got {v}"))
        };
        let ordered = |low: f64, high: f64| {
            (low < high)
                .then_some(())
                .ok_or_else(|| format!("`low` ({low}) must be below `high` ({high})"))
        };
        let positive = |key: &str, v: f64| {
            (v > 0.0)
                .then_some(())
                .ok_or_else(|| format!("`{key}` must be above 0, got {v}"))
        };
        match *self {
            Transform::Sigmoid { low, high, k } | Transform::ReverseSigmoid { low, high, k } => {
                finite("low", low)?;
                finite("high", high)?;
                finite("k", k)?;
                ordered(low, high)?;
                positive("k", k)
            }
            Transform::DoubleSigmoid {
                low,
                high,
                width,
                k,
            } => {
                finite("low", low)?;
                finite("high", high)?;
                finite("width", width)?;
                finite("k", k)?;
                (low <= high)
                    .then_some(())
                    .ok_or_else(|| format!("`low` ({low}) must not be above `high` ({high})"))?;
                positive("width", width)?;
                positive("k", k)
            }
            Transform::Step { low, high } => {
                if let Some(low) = low {
                    finite("low", low)?;
                }
                if let Some(high) = high {
                    finite("high", high)?;
                }
                match (low, high) {
                    (None, None) => Err("a step needs `low`, `high` or both".into()),
                    (Some(low), Some(high)) if low > high => {
                        Err(format!("`low` ({low}) must not be above `high` ({high})"))
                    }
                    _ => Ok(()),
                }
            }
            Transform::Linear { low, high } => {
                finite("low", low)?;
                finite("high", high)?;
                (low != high)
                    .then_some(())
                    .ok_or_else(|| format!("`low` and `high` must differ, both are {low}"))
            }
        }
    }

    /// The transformed value of `x`; NaN stays NaN (the caller decides what a NaN score is).
    pub fn apply(&self, x: f64) -> f64 {
        if x.is_nan() {
            return f64::NAN;
        }
        match *self {
            Transform::Sigmoid { low, high, k } => sigmoid(x, low, high, k),
            Transform::ReverseSigmoid { low, high, k } => reverse_sigmoid(x, low, high, k),
            Transform::DoubleSigmoid {
                low,
                high,
                width,
                k,
            } => sigmoid(x, low - width, low, k) * reverse_sigmoid(x, high, high + width, k),
            Transform::Step { low, high } => {
                let above = low.is_none_or(|low| x >= low);
                let below = high.is_none_or(|high| x <= high);
                if above && below {
                    1.0
                } else {
                    0.0
                }
            }
            Transform::Linear { low, high } => ((x - low) / (high - low)).clamp(0.0, 1.0),
        }
    }
}

fn sigmoid(x: f64, low: f64, high: f64, k: f64) -> f64 {
    1.0 / (1.0 + 10f64.powf(k * ((high + low) / 2.0 - x) * 10.0 / (high - low)))
}

fn reverse_sigmoid(x: f64, low: f64, high: f64, k: f64) -> f64 {
    1.0 / (1.0 + 10f64.powf(k * (x - (high + low) / 2.0) * 10.0 / (high - low)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn sigmoids_pass_their_landmarks() {
        let s = Transform::Sigmoid {
            low: 200.0,
            high: 500.0,
            k: 0.25,
        };
        // 10^(±1.25) at the bounds.
        let at_low = 1.0 / (1.0 + 10f64.powf(1.25));
        assert!(close(s.apply(200.0), at_low));
        assert!(close(s.apply(350.0), 0.5));
        assert!(close(s.apply(500.0), 1.0 - at_low));
        let r = Transform::ReverseSigmoid {
            low: 200.0,
            high: 500.0,
            k: 0.25,
        };
        for x in [0.0, 200.0, 333.0, 500.0, 900.0] {
            assert!(close(r.apply(x), 1.0 - s.apply(x)), "{x}");
        }
        assert!(s.apply(f64::NAN).is_nan());
    }

    #[test]
    fn double_sigmoid_is_a_window() {
        let w = Transform::DoubleSigmoid {
            low: 300.0,
            high: 400.0,
            width: 50.0,
            k: 0.25,
        };
        assert!(w.apply(350.0) > 0.89);
        assert!(w.apply(200.0) < 1e-3 && w.apply(500.0) < 1e-3);
        // Half-way up the rise, where the fall has not started.
        assert!((w.apply(275.0) - 0.5).abs() < 1e-6);
        let rise = 1.0 / (1.0 + 10f64.powf(1.25));
        assert!((w.apply(250.0) - rise).abs() < 1e-4);
    }

    #[test]
    fn step_and_linear() {
        let step = Transform::Step {
            low: Some(1.0),
            high: None,
        };
        assert_eq!(
            (step.apply(0.99), step.apply(1.0), step.apply(1e9)),
            (0.0, 1.0, 1.0)
        );
        let window = Transform::Step {
            low: Some(1.0),
            high: Some(2.0),
        };
        assert_eq!((window.apply(2.0), window.apply(2.01)), (1.0, 0.0));
        let sa = Transform::Linear {
            low: 10.0,
            high: 1.0,
        };
        assert!(close(sa.apply(3.25), (10.0 - 3.25) / 9.0));
        assert_eq!((sa.apply(0.5), sa.apply(11.0)), (1.0, 0.0));
    }

    #[test]
    fn parameters_are_checked_and_read_from_toml() {
        #[derive(Deserialize)]
        struct Holder {
            transform: Transform,
        }
        let read = |text: &str| toml::from_str::<Holder>(text).map(|h| h.transform);
        let t = read(r#"transform = { kind = "sigmoid", low = 0.2, high = 0.8 }"#).unwrap();
        assert_eq!(
            t,
            Transform::Sigmoid {
                low: 0.2,
                high: 0.8,
                k: 0.25
            }
        );
        assert!(t.check().is_ok());
        let unknown = read(r#"transform = { kind = "sigmoid", low = 0, high = 1, steep = 2 }"#);
        assert!(unknown.unwrap_err().to_string().contains("steep"));
        assert!(read(r#"transform = { kind = "cubic" }"#).is_err());
        let backwards = read(r#"transform = { kind = "sigmoid", low = 2, high = 1 }"#).unwrap();
        assert!(backwards.check().unwrap_err().contains("`low`"));
        let flat = read(r#"transform = { kind = "linear", low = 1, high = 1 }"#).unwrap();
        assert!(flat.check().is_err());
        let open = read(r#"transform = { kind = "step" }"#).unwrap();
        assert!(open.check().unwrap_err().contains("needs"));
        let thin = read(r#"transform = { kind = "double_sigmoid", low = 1, high = 2, width = 0 }"#)
            .unwrap();
        assert!(thin.check().unwrap_err().contains("width"));
    }
}
