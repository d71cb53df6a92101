//! CSV cells that a spreadsheet shows as text, never runs as a formula (CSV injection).
//!
//! Spreadsheets evaluate a cell that begins with `=`, `+`, `-` or `@` (and some a tab or carriage
//! return before them) as a formula, so a score-job input `=HYPERLINK(...)` exported as CSV would run
//! when the file is opened. As OWASP recommends, such a cell is written with a leading apostrophe,
//! which spreadsheets take as "this is text" and do not display; the CSV writer then quotes it as
//! any field. A cell that is a plain number (`-0.25`, `+1e-3`) is left alone: a spreadsheet reads
//! it as the number it is, and escaping it would turn every negative value into text.

use std::borrow::Cow;

/// The characters that make a spreadsheet read a cell as a formula.
const FORMULA_STARTS: [char; 6] = ['=', '+', '-', '@', '\t', '\r'];

/// `value` as a cell that no spreadsheet evaluates: prefixed with `'` when it begins with a formula
/// character and is not a number.
pub fn cell(value: &str) -> Cow<'_, str> {
    let formula = value.starts_with(FORMULA_STARTS) && value.parse::<f64>().is_err();
    if formula {
        Cow::Owned(format!("'{value}"))
    } else {
        Cow::Borrowed(value)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formulas_are_escaped_and_numbers_are_not() {
        for (value, written) in [
            ("=cmd|' /C calc'!A0", "'=cmd|' /C calc'!A0"),
            ("+SUM(A1:A2)", "'+SUM(A1:A2)"),
            ("-2+3", "'-2+3"),
            ("@SUM(1)", "'@SUM(1)"),
            ("\t=1", "'\t=1"),
            ("\r=1", "'\r=1"),
            ("-0.25", "-0.25"),
            ("+1e-3", "+1e-3"),
            ("CCO", "CCO"),
            ("c1ccccc1", "c1ccccc1"),
            ("", ""),
            ("a=b", "a=b"),
        ] {
            assert_eq!(cell(value), written, "{value:?}");
        }
    }
}
