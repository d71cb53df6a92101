//! The one rule for the names and tags that people give things (runs, tags, studies, a study's
//! methods), wherever they enter: the API, a study file, the command line.
//!
//! * A **label** (a run's name, a tag) is only ever shown, as text: 1 to `max` characters, not blank,
//!   no control characters.
//! * A **file name** (a study's name, a method's) also becomes a path component (`runs/studies/NAME`,
//!   `NAME-report/` in a report archive, `NAME-seed0/`): 1 to [`MAX_NAME_CHARS`] letters, digits,
//!   `-`, `_` or `.`, and neither `.` nor `..`, which would name the directory itself or its parent.
//!
//! A refused value is never echoed whole: [`shown`] quotes at most [`SHOWN_CHARS`] of it.

/// Longest name of anything (a run, a study, a method).
pub const MAX_NAME_CHARS: usize = 100;
/// Longest tag.
pub const MAX_TAG_CHARS: usize = 50;
/// How much of a refused value an error quotes.
pub const SHOWN_CHARS: usize = 40;

/// Why a name or tag was refused; the message names the field and the rule.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what} must be {rule}; got {shown}")]
pub struct NameError {
    what: String,
    rule: String,
    shown: String,
}

impl NameError {
    fn new(what: &str, rule: String, value: &str) -> Self {
        NameError {
            what: what.to_owned(),
            rule,
            shown: shown(value),
        }
    }
}

/// A label's rule ([`check_label`], less its length) as a JSON Schema pattern: something not blank,
/// and no control character (Unicode Cc: U+0000 to U+001F, U+007F to U+009F).
pub const LABEL_PATTERN: &str = "^[^\\u0000-\\u001f\\u007f-\\u009f]*\
    [^\\s\\u0000-\\u001f\\u007f-\\u009f][^\\u0000-\\u001f\\u007f-\\u009f]*$";

/// Checks a label: 1 to `max` characters, not blank, no control characters.
pub fn check_label(what: &str, value: &str, max: usize) -> Result<(), NameError> {
    let ok = !value.trim().is_empty()
        && value.chars().count() <= max
        && !value.chars().any(char::is_control);
    ok.then_some(()).ok_or_else(|| {
        NameError::new(
            what,
            format!("1 to {max} characters, not blank, without control characters"),
            value,
        )
    })
}

/// Checks a name that becomes a file-name component: 1 to [`MAX_NAME_CHARS`] letters, digits, `-`,
/// `_` or `.`, and not `.` or `..`.
pub fn check_file_name(what: &str, value: &str) -> Result<(), NameError> {
    let ok = !value.is_empty()
        && value.chars().count() <= MAX_NAME_CHARS
        && value
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
        && value != "."
        && value != "..";
    ok.then_some(()).ok_or_else(|| {
        NameError::new(
            what,
            format!("1 to {MAX_NAME_CHARS} letters, digits, '-', '_' or '.' (not \".\" or \"..\")"),
            value,
        )
    })
}

/// `value` quoted for an error message: whole when short, else its first [`SHOWN_CHARS`]
/// characters and how long it was.
pub fn shown(value: &str) -> String {
    let count = value.chars().count();
    if count <= SHOWN_CHARS {
        format!("{value:?}")
    } else {
        let head: String = value.chars().take(SHOWN_CHARS).collect();
        format!("{head:?}... ({count} characters)")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels() {
        assert!(check_label("name", "TB, seed 3 (α = 10)", 100).is_ok());
        assert!(check_label("name", &"x".repeat(100), 100).is_ok());
        for bad in ["", "   ", "a\nb", "tab\there", &"x".repeat(101)] {
            assert!(check_label("name", bad, 100).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn file_names() {
        for good in ["paper-sEH", "a.b_c", "x", &"n".repeat(100)] {
            assert!(check_file_name("study name", good).is_ok(), "{good:?}");
        }
        for bad in [
            "",
            ".",
            "..",
            "a/b",
            "a b",
            "naïve",
            "../up",
            &"n".repeat(101),
        ] {
            assert!(check_file_name("study name", bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn errors_quote_a_bounded_part_of_the_value() {
        let long = "y".repeat(100_000);
        let message = check_file_name("study name", &long)
            .unwrap_err()
            .to_string();
        assert!(message.len() < 200, "{message}");
        assert!(
            message.starts_with("study name must be 1 to 100"),
            "{message}"
        );
        assert!(message.contains("(100000 characters)"), "{message}");
        let message = check_label("a tag", "a\u{7}", 50).unwrap_err().to_string();
        assert!(message.ends_with(r#"got "a\u{7}""#), "{message}");
    }
}
