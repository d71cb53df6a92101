//! Reading JSONL/text input a chunk of lines at a time, so that no line is dropped: a line that is not
//! UTF-8 or is longer than the limit becomes an error for that line, and reading goes on.

use std::io::{BufRead, Read};

use anyhow::Context;

/// Longest line read whole (longer ones are reported, not loaded).
pub const MAX_LINE_BYTES: usize = 4 << 20;

/// One input line: its 1-based number and its text, or why it cannot be read.
pub type Line = (usize, Result<String, String>);

/// Reads up to `max_lines` lines; returns an empty vector at the end of the input. `line_no` counts
/// lines across calls; `bytes_read` the bytes consumed, for progress bars.
pub fn read_chunk(
    reader: &mut impl BufRead,
    max_lines: usize,
    line_no: &mut usize,
    bytes_read: &mut u64,
) -> anyhow::Result<Vec<Line>> {
    let mut chunk = Vec::with_capacity(max_lines.min(4096));
    while chunk.len() < max_lines {
        let mut bytes = Vec::new();
        let n = Read::take(&mut *reader, MAX_LINE_BYTES as u64 + 1)
            .read_until(b'\n', &mut bytes)
            .context("reading the input")?;
        if n == 0 {
            break;
        }
        *bytes_read += n as u64;
        *line_no += 1;
        if bytes.len() > MAX_LINE_BYTES && bytes.last() != Some(&b'\n') {
            // Skip the rest of the overlong line.
            let mut rest = Vec::new();
            loop {
                rest.clear();
                let m = Read::take(&mut *reader, 1 << 20)
                    .read_until(b'\n', &mut rest)
                    .context("reading the input")?;
                *bytes_read += m as u64;
                if m == 0 || rest.last() == Some(&b'\n') {
                    break;
                }
            }
            chunk.push((
                *line_no,
                Err(format!("line longer than {MAX_LINE_BYTES} bytes")),
            ));
            continue;
        }
        let text = String::from_utf8(bytes)
            .map(|s| s.trim_end_matches(['\n', '\r']).to_owned())
            .map_err(|_| "the line is not valid UTF-8".to_owned());
        chunk.push((*line_no, text));
    }
    Ok(chunk)
}

/// Opens `path`, or standard input when it is `None`; also returns the input's size when known.
pub fn open_input(
    path: Option<&std::path::Path>,
) -> anyhow::Result<(Box<dyn BufRead>, Option<u64>)> {
    Ok(match path {
        Some(path) => {
            let file =
                std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
            let size = file.metadata().ok().map(|m| m.len());
            (Box::new(std::io::BufReader::new(file)), size)
        }
        None => (Box::new(std::io::BufReader::new(std::io::stdin())), None),
    })
}
