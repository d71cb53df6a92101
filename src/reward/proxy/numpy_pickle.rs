//! Reads a pickled Python list of float32 numpy arrays (the original proxy weights file of Bengio et
//! al. 2021, `best_params.pkl.gz`), without Python.
//!
//! This is a small pickle machine for exactly what numpy writes for such a list — `_reconstruct` +
//! `__setstate__` of each array, `dtype('f4')` — and it refuses anything else; it never executes code.

use std::collections::HashMap;

/// One float32 array in C order.
#[derive(Debug, Clone, PartialEq)]
pub struct NpArray {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

#[derive(Debug, Clone)]
enum Value {
    Mark,
    None,
    Bool(bool),
    Int(i64),
    Bytes(Vec<u8>),
    Str(String),
    Tuple(Vec<Value>),
    List(Vec<Value>),
    Global(String),
    /// An ndarray awaiting its `__setstate__`.
    EmptyArray,
    Array(NpArray),
    Dtype(String),
}

/// Parses the pickle bytes of a list of float32 arrays.
pub fn read_array_list(bytes: &[u8]) -> Result<Vec<NpArray>, String> {
    let mut r = Reader { bytes, pos: 0 };
    let mut stack: Vec<Value> = Vec::new();
    let mut memo: HashMap<u32, Value> = HashMap::new();
    let pop = |stack: &mut Vec<Value>| stack.pop().ok_or_else(|| "stack underflow".to_owned());
    let pop_mark = |stack: &mut Vec<Value>| -> Result<Vec<Value>, String> {
        let at = stack
            .iter()
            .rposition(|v| matches!(v, Value::Mark))
            .ok_or("no mark on the stack")?;
        let items = stack.split_off(at + 1);
        stack.pop();
        Ok(items)
    };
    loop {
        let op = r.u8()?;
        match op {
            0x80 => {
                r.u8()?; // PROTO n
            }
            0x95 => {
                r.take(8)?; // FRAME length
            }
            b'.' => break,
            b'(' => stack.push(Value::Mark),
            b']' => stack.push(Value::List(Vec::new())),
            b')' => stack.push(Value::Tuple(Vec::new())),
            b'N' => stack.push(Value::None),
            0x88 => stack.push(Value::Bool(true)),
            0x89 => stack.push(Value::Bool(false)),
            b'K' => stack.push(Value::Int(i64::from(r.u8()?))),
            b'M' => stack.push(Value::Int(i64::from(u16::from_le_bytes(r.array()?)))),
            b'J' => stack.push(Value::Int(i64::from(i32::from_le_bytes(r.array()?)))),
            b'C' => {
                let n = usize::from(r.u8()?);
                stack.push(Value::Bytes(r.take(n)?.to_vec()));
            }
            b'B' => {
                let n = u32::from_le_bytes(r.array()?) as usize;
                stack.push(Value::Bytes(r.take(n)?.to_vec()));
            }
            b'X' | 0x8c => {
                let n = if op == b'X' {
                    u32::from_le_bytes(r.array()?) as usize
                } else {
                    usize::from(r.u8()?)
                };
                let s = std::str::from_utf8(r.take(n)?).map_err(|_| "invalid UTF-8 string")?;
                stack.push(Value::Str(s.to_owned()));
            }
            b'c' => {
                let module = r.line()?;
                let name = r.line()?;
                stack.push(Value::Global(format!("{module}.{name}")));
            }
            0x85..=0x87 => {
                let k = usize::from(op - 0x84);
                if stack.len() < k {
                    return Err("stack underflow".into());
                }
                let items = stack.split_off(stack.len() - k);
                stack.push(Value::Tuple(items));
            }
            b't' => {
                let items = pop_mark(&mut stack)?;
                stack.push(Value::Tuple(items));
            }
            b'a' => {
                let item = pop(&mut stack)?;
                match stack.last_mut() {
                    Some(Value::List(list)) => list.push(item),
                    _ => return Err("APPEND to a non-list".into()),
                }
            }
            b'e' => {
                let items = pop_mark(&mut stack)?;
                match stack.last_mut() {
                    Some(Value::List(list)) => list.extend(items),
                    _ => return Err("APPENDS to a non-list".into()),
                }
            }
            b'q' => {
                let key = u32::from(r.u8()?);
                memo.insert(key, stack.last().ok_or("memo of an empty stack")?.clone());
            }
            b'r' => {
                let key = u32::from_le_bytes(r.array()?);
                memo.insert(key, stack.last().ok_or("memo of an empty stack")?.clone());
            }
            0x94 => {
                let key = memo.len() as u32;
                memo.insert(key, stack.last().ok_or("memo of an empty stack")?.clone());
            }
            b'h' | b'j' => {
                let key = if op == b'h' {
                    u32::from(r.u8()?)
                } else {
                    u32::from_le_bytes(r.array()?)
                };
                stack.push(memo.get(&key).ok_or("unknown memo key")?.clone());
            }
            b'R' => {
                let args = pop(&mut stack)?;
                let callable = pop(&mut stack)?;
                stack.push(reduce(callable, args)?);
            }
            b'b' => {
                let state = pop(&mut stack)?;
                let object = pop(&mut stack)?;
                stack.push(build(object, state)?);
            }
            other => {
                return Err(format!(
                    "unsupported pickle opcode 0x{other:02x} at byte {}",
                    r.pos - 1
                ))
            }
        }
    }
    match stack.pop() {
        Some(Value::List(items)) => items
            .into_iter()
            .map(|v| match v {
                Value::Array(a) => Ok(a),
                _ => Err("the list holds something other than numpy arrays".to_owned()),
            })
            .collect(),
        _ => Err("the pickle does not hold a list".into()),
    }
}

fn reduce(callable: Value, args: Value) -> Result<Value, String> {
    let Value::Global(name) = callable else {
        return Err("REDUCE of something that is not a global".into());
    };
    match (name.as_str(), args) {
        ("numpy.core.multiarray._reconstruct", _) => Ok(Value::EmptyArray),
        ("numpy.dtype", Value::Tuple(items)) => match items.first() {
            Some(Value::Str(code)) => Ok(Value::Dtype(code.clone())),
            _ => Err("numpy.dtype without a type code".into()),
        },
        (other, _) => Err(format!(
            "refusing to call {other}: only numpy arrays are read"
        )),
    }
}

fn build(object: Value, state: Value) -> Result<Value, String> {
    match (object, state) {
        (Value::Dtype(code), Value::Tuple(items)) => match items.get(1) {
            Some(Value::Str(order)) if order == ">" => {
                Err("big-endian arrays are not supported".into())
            }
            _ => Ok(Value::Dtype(code)),
        },
        (Value::EmptyArray, Value::Tuple(items)) => {
            let [_, Value::Tuple(shape), Value::Dtype(code), Value::Bool(fortran), Value::Bytes(data)] =
                items.as_slice()
            else {
                return Err("unexpected ndarray state".into());
            };
            if code != "f4" {
                return Err(format!("dtype {code} is not float32"));
            }
            if *fortran {
                return Err("Fortran-ordered arrays are not supported".into());
            }
            let shape = shape
                .iter()
                .map(|d| match d {
                    Value::Int(n) if *n >= 0 => Ok(*n as usize),
                    _ => Err("bad array shape".to_owned()),
                })
                .collect::<Result<Vec<_>, _>>()?;
            let len: usize = shape.iter().product();
            if data.len() != 4 * len {
                return Err(format!("array of shape {shape:?} has {} bytes", data.len()));
            }
            let data = data
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            Ok(Value::Array(NpArray { shape, data }))
        }
        _ => Err("BUILD of an unsupported object".into()),
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.bytes.len());
        let end = end.ok_or_else(|| "truncated pickle".to_owned())?;
        let out = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(out)
    }

    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], String> {
        Ok(self.take(N)?.try_into().expect("take returns N bytes"))
    }

    fn line(&mut self) -> Result<String, String> {
        let rest = &self.bytes[self.pos..];
        let end = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or("unterminated line")?;
        let line = std::str::from_utf8(&rest[..end]).map_err(|_| "invalid UTF-8 line")?;
        self.pos += end + 1;
        Ok(line.to_owned())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_what_is_not_an_array_list() {
        assert!(read_array_list(b"").is_err());
        // A pickle calling os.system: GLOBAL 'os system', a string argument, REDUCE.
        let evil = b"\x80\x03cos\nsystem\nX\x02\x00\x00\x00ls\x85R.";
        let err = read_array_list(evil).unwrap_err();
        assert!(err.contains("refusing to call os.system"), "{err}");
    }
}
