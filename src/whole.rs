//! Integers as JSON Schema counts them: `12` and `12.0` (a number whose value is whole) are the same
//! integer; `12.5`, `-1` for an unsigned field and out-of-range values are refused, never rounded.

use serde::{Deserialize, Deserializer};

fn integer<'de, D: Deserializer<'de>, T: TryFrom<i128>>(d: D) -> Result<T, D::Error> {
    use serde::de::Error;
    let n = serde_json::Number::deserialize(d)?;
    let value: i128 = if let Some(v) = n.as_i64() {
        v.into()
    } else if let Some(v) = n.as_u64() {
        v.into()
    } else {
        let f = n.as_f64().unwrap_or(f64::NAN);
        // Whole and exactly representable: |f| < 2^63 holds every value i64 can take.
        if f.fract() != 0.0 || !f.is_finite() || f.abs() >= 9.2e18 {
            return Err(D::Error::custom(format!("must be a whole number, got {n}")));
        }
        f as i128
    };
    T::try_from(value).map_err(|_| {
        D::Error::custom(if value < 0 {
            format!("must be a whole number, at least 0, got {n}")
        } else {
            format!("is too large, got {n}")
        })
    })
}

pub fn required<'de, D: Deserializer<'de>, T: TryFrom<i128>>(d: D) -> Result<T, D::Error> {
    integer(d)
}

/// For `Option` fields (with `#[serde(default)]`): null or absent is `None`.
pub fn optional<'de, D: Deserializer<'de>, T: TryFrom<i128>>(d: D) -> Result<Option<T>, D::Error> {
    Option::<serde_json::Number>::deserialize(d)?
        .map(|n| integer(n).map_err(serde::de::Error::custom))
        .transpose()
}

#[cfg(test)]
mod tests {
    #[derive(Debug, serde::Deserialize)]
    struct Body {
        #[serde(deserialize_with = "super::required")]
        n: usize,
        #[serde(default, deserialize_with = "super::optional")]
        k: Option<u64>,
    }

    fn parse(json: &str) -> Result<Body, serde_json::Error> {
        serde_json::from_str(json)
    }

    #[test]
    fn whole_numbers_are_integers_and_nothing_else_is() {
        let b = parse(r#"{"n": 12.0, "k": 3}"#).unwrap();
        assert_eq!((b.n, b.k), (12, Some(3)));
        assert_eq!(parse(r#"{"n": 12}"#).unwrap().k, None);
        assert_eq!(parse(r#"{"n": 1, "k": null}"#).unwrap().k, None);
        assert_eq!(parse(r#"{"n": 1e3}"#).unwrap().n, 1000);
        for bad in [
            r#"{"n": 12.5}"#,
            r#"{"n": -1}"#,
            r#"{"n": "12"}"#,
            r#"{"n": 1e300}"#,
            r#"{"n": 1, "k": -2.0}"#,
        ] {
            assert!(parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn refusals_say_what_is_wanted() {
        let words = |json| parse(json).unwrap_err().to_string();
        assert!(words(r#"{"n": -5}"#).starts_with("must be a whole number, at least 0, got -5"));
        assert!(words(r#"{"n": 2.5}"#).starts_with("must be a whole number, got 2.5"));
    }
}
