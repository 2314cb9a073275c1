//! The Python pickles that PyTables stores as HDF5 attributes (`pickle.dumps(value, 0)`: the
//! text protocol 0), decoded into plain values. pandas keeps a table's metadata this way:
//! `non_index_axes` (the column labels), `info` (the level names), `values_cols`,
//! `index_cols`, `<block>_kind`.
//!
//! Only the data opcodes are understood (lists, tuples, dicts, str/bytes, int, float, bool,
//! None, memo put/get); anything that would build an object (`c`, `R`, `b`, ...) is an error, so
//! no attribute can run code or build something unexpected.

/// A decoded pickle value.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum PyValue {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    /// `str` (and py2 `str` / bytes, decoded as Latin-1).
    Str(String),
    List(Vec<PyValue>),
    Tuple(Vec<PyValue>),
    /// Key-value pairs in insertion order.
    Dict(Vec<(PyValue, PyValue)>),
}

impl PyValue {
    /// The items of a list or tuple.
    pub(crate) fn items(&self) -> Option<&[PyValue]> {
        match self {
            PyValue::List(v) | PyValue::Tuple(v) => Some(v),
            _ => None,
        }
    }

    /// The string of a `Str`.
    pub(crate) fn as_str(&self) -> Option<&str> {
        match self {
            PyValue::Str(s) => Some(s),
            _ => None,
        }
    }

    /// The value of a dict entry whose key equals `key`.
    pub(crate) fn get(&self, key: &PyValue) -> Option<&PyValue> {
        match self {
            PyValue::Dict(kv) => kv.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }
}

enum Slot {
    Mark,
    Value(PyValue),
}

/// Decode a protocol-0 pickle. `Err` says what is wrong and at which byte.
pub(crate) fn loads(bytes: &[u8]) -> Result<PyValue, String> {
    let mut stack: Vec<Slot> = Vec::new();
    let mut memo: std::collections::HashMap<i64, PyValue> = std::collections::HashMap::new();
    let mut pos = 0usize;
    // The text up to the next newline (excluded), advancing past it.
    let line = |pos: &mut usize| -> Result<&[u8], String> {
        let start = *pos;
        match bytes[start..].iter().position(|&b| b == b'\n') {
            Some(n) => {
                *pos = start + n + 1;
                Ok(&bytes[start..start + n])
            }
            None => Err(format!("byte {start}: unterminated argument")),
        }
    };
    let pop_value = |stack: &mut Vec<Slot>, at: usize| -> Result<PyValue, String> {
        match stack.pop() {
            Some(Slot::Value(v)) => Ok(v),
            _ => Err(format!("byte {at}: stack underflow")),
        }
    };
    // Everything above the topmost mark, removing the mark.
    let pop_mark = |stack: &mut Vec<Slot>, at: usize| -> Result<Vec<PyValue>, String> {
        let Some(m) = stack.iter().rposition(|s| matches!(s, Slot::Mark)) else {
            return Err(format!("byte {at}: no mark on the stack"));
        };
        let items = stack
            .drain(m + 1..)
            .map(|s| match s {
                Slot::Value(v) => v,
                Slot::Mark => PyValue::None,
            })
            .collect();
        stack.pop();
        Ok(items)
    };
    let int_arg = |arg: &[u8], at: usize| -> Result<i64, String> {
        let s = std::str::from_utf8(arg).map_err(|_| format!("byte {at}: bad integer"))?;
        let s = s.strip_suffix('L').unwrap_or(s);
        s.trim()
            .parse::<i64>()
            .map_err(|_| format!("byte {at}: bad integer `{s}`"))
    };
    loop {
        let Some(&op) = bytes.get(pos) else {
            return Err(format!("byte {pos}: ends without the STOP opcode"));
        };
        let at = pos;
        pos += 1;
        match op {
            b'.' => {
                let v = pop_value(&mut stack, at)?;
                return if stack.is_empty() {
                    Ok(v)
                } else {
                    Err(format!("byte {at}: values left on the stack at STOP"))
                };
            }
            b'(' => stack.push(Slot::Mark),
            b'N' => stack.push(Slot::Value(PyValue::None)),
            b'I' => {
                let arg = line(&mut pos)?;
                let v = match arg {
                    b"01" => PyValue::Bool(true),
                    b"00" => PyValue::Bool(false),
                    _ => PyValue::Int(int_arg(arg, at)?),
                };
                stack.push(Slot::Value(v));
            }
            b'L' => {
                let arg = line(&mut pos)?;
                stack.push(Slot::Value(PyValue::Int(int_arg(arg, at)?)));
            }
            b'F' => {
                let arg = line(&mut pos)?;
                let s = std::str::from_utf8(arg).map_err(|_| format!("byte {at}: bad float"))?;
                let v = s
                    .trim()
                    .parse::<f64>()
                    .map_err(|_| format!("byte {at}: bad float `{s}`"))?;
                stack.push(Slot::Value(PyValue::Float(v)));
            }
            b'V' => {
                let arg = line(&mut pos)?;
                stack.push(Slot::Value(PyValue::Str(raw_unicode_escape(arg, at)?)));
            }
            b'S' => {
                let arg = line(&mut pos)?;
                stack.push(Slot::Value(PyValue::Str(quoted_string(arg, at)?)));
            }
            b'l' => {
                let items = pop_mark(&mut stack, at)?;
                stack.push(Slot::Value(PyValue::List(items)));
            }
            b't' => {
                let items = pop_mark(&mut stack, at)?;
                stack.push(Slot::Value(PyValue::Tuple(items)));
            }
            b'd' => {
                let items = pop_mark(&mut stack, at)?;
                if items.len() % 2 != 0 {
                    return Err(format!("byte {at}: odd number of dict items"));
                }
                let mut kv = Vec::with_capacity(items.len() / 2);
                let mut it = items.into_iter();
                while let (Some(k), Some(v)) = (it.next(), it.next()) {
                    kv.push((k, v));
                }
                stack.push(Slot::Value(PyValue::Dict(kv)));
            }
            b'a' | b'e' => {
                let new = if op == b'a' {
                    vec![pop_value(&mut stack, at)?]
                } else {
                    pop_mark(&mut stack, at)?
                };
                match stack.last_mut() {
                    Some(Slot::Value(PyValue::List(l))) => l.extend(new),
                    _ => return Err(format!("byte {at}: append to something not a list")),
                }
            }
            b's' | b'u' => {
                let new = if op == b's' {
                    let v = pop_value(&mut stack, at)?;
                    let k = pop_value(&mut stack, at)?;
                    vec![k, v]
                } else {
                    pop_mark(&mut stack, at)?
                };
                if new.len() % 2 != 0 {
                    return Err(format!("byte {at}: odd number of dict items"));
                }
                match stack.last_mut() {
                    Some(Slot::Value(PyValue::Dict(d))) => {
                        let mut it = new.into_iter();
                        while let (Some(k), Some(v)) = (it.next(), it.next()) {
                            match d.iter_mut().find(|(dk, _)| *dk == k) {
                                Some(e) => e.1 = v,
                                None => d.push((k, v)),
                            }
                        }
                    }
                    _ => return Err(format!("byte {at}: set item on something not a dict")),
                }
            }
            b'p' => {
                let arg = line(&mut pos)?;
                let n = int_arg(arg, at)?;
                match stack.last() {
                    Some(Slot::Value(v)) => {
                        memo.insert(n, v.clone());
                    }
                    _ => return Err(format!("byte {at}: PUT with nothing to store")),
                }
            }
            b'g' => {
                let arg = line(&mut pos)?;
                let n = int_arg(arg, at)?;
                let v = memo
                    .get(&n)
                    .cloned()
                    .ok_or_else(|| format!("byte {at}: GET of unknown memo {n}"))?;
                stack.push(Slot::Value(v));
            }
            b'0' => {
                stack.pop();
            }
            b'2' => match stack.last() {
                Some(Slot::Value(v)) => {
                    let v = v.clone();
                    stack.push(Slot::Value(v));
                }
                _ => return Err(format!("byte {at}: DUP of nothing")),
            },
            other => {
                return Err(format!(
                    "byte {at}: opcode `{}` is not a plain value (only lists, tuples, dicts, \
                     strings and numbers are read)",
                    (other as char).escape_default()
                ))
            }
        }
    }
}

/// Python's `raw-unicode-escape`: bytes are Latin-1 code points, `\uXXXX` / `\UXXXXXXXX` escape.
fn raw_unicode_escape(arg: &[u8], at: usize) -> Result<String, String> {
    let mut out = String::with_capacity(arg.len());
    let mut i = 0;
    while i < arg.len() {
        let b = arg[i];
        if b == b'\\' && i + 1 < arg.len() && (arg[i + 1] == b'u' || arg[i + 1] == b'U') {
            let n = if arg[i + 1] == b'u' { 4 } else { 8 };
            let hex = arg
                .get(i + 2..i + 2 + n)
                .and_then(|h| std::str::from_utf8(h).ok())
                .and_then(|h| u32::from_str_radix(h, 16).ok())
                .and_then(char::from_u32)
                .ok_or_else(|| format!("byte {at}: bad \\u escape in a string"))?;
            out.push(hex);
            i += 2 + n;
        } else {
            out.push(b as char);
            i += 1;
        }
    }
    Ok(out)
}

/// A protocol-0 `S` argument: a Python repr of a byte string, `'...'` or `"..."`.
fn quoted_string(arg: &[u8], at: usize) -> Result<String, String> {
    let bad = || format!("byte {at}: bad quoted string");
    let (&q, rest) = arg.split_first().ok_or_else(bad)?;
    if !(q == b'\'' || q == b'"') || rest.last() != Some(&q) {
        return Err(bad());
    }
    let body = &rest[..rest.len() - 1];
    let mut out = String::with_capacity(body.len());
    let mut i = 0;
    while i < body.len() {
        let b = body[i];
        if b != b'\\' {
            out.push(b as char);
            i += 1;
            continue;
        }
        let e = *body.get(i + 1).ok_or_else(bad)?;
        i += 2;
        match e {
            b'n' => out.push('\n'),
            b't' => out.push('\t'),
            b'r' => out.push('\r'),
            b'\\' | b'\'' | b'"' => out.push(e as char),
            b'x' => {
                let h = body
                    .get(i..i + 2)
                    .and_then(|h| std::str::from_utf8(h).ok())
                    .and_then(|h| u8::from_str_radix(h, 16).ok())
                    .ok_or_else(bad)?;
                out.push(h as char);
                i += 2;
            }
            _ => return Err(bad()),
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &str) -> PyValue {
        PyValue::Str(v.into())
    }

    #[test]
    fn import_pickle_pytables_attributes() {
        // `non_index_axes` of a real DeepLabCut file (PyTables, protocol 0), shortened.
        let v = loads(
            b"(lp0\n(L1L\n(lp1\n(VDLC_x\np2\nVbodypart1\np3\nVx\np4\ntp5\na(g2\ng3\nVy\np6\ntp7\natp8\na.",
        )
        .unwrap();
        assert_eq!(
            v,
            PyValue::List(vec![PyValue::Tuple(vec![
                PyValue::Int(1),
                PyValue::List(vec![
                    PyValue::Tuple(vec![s("DLC_x"), s("bodypart1"), s("x")]),
                    PyValue::Tuple(vec![s("DLC_x"), s("bodypart1"), s("y")]),
                ]),
            ])])
        );
        // `info`: a dict keyed by int and str.
        let v = loads(
            b"(dp0\nI1\n(dp1\nVnames\np2\n(lp3\nVscorer\np4\naVcoords\np5\nasVtype\np6\nVMultiIndex\np7\nssVindex\np8\n(dp9\ns.",
        )
        .unwrap();
        let level = v.get(&PyValue::Int(1)).unwrap();
        assert_eq!(
            level.get(&s("names")).unwrap(),
            &PyValue::List(vec![s("scorer"), s("coords")])
        );
        assert_eq!(level.get(&s("type")).unwrap(), &s("MultiIndex"));
        assert_eq!(v.get(&s("index")).unwrap(), &PyValue::Dict(vec![]));
        // Escapes, bools, floats, None, py2 byte strings.
        assert_eq!(
            loads(b"(V\\u00e9t\\u005cx\nI01\nF0.5\nNS'a\\'b\\x41'\ntp0\n.").unwrap(),
            PyValue::Tuple(vec![
                s("\u{e9}t\\x"),
                PyValue::Bool(true),
                PyValue::Float(0.5),
                PyValue::None,
                s("a'bA"),
            ])
        );
    }

    #[test]
    fn import_pickle_refuses_objects_and_garbage() {
        let e = loads(b"cos\nsystem\n(S'echo'\ntR.").unwrap_err();
        assert!(
            e.starts_with("byte 0: opcode `c` is not a plain value"),
            "{e}"
        );
        assert!(loads(b"(lp0\n").unwrap_err().contains("without the STOP"));
        assert!(loads(b"g7\n.").unwrap_err().contains("unknown memo 7"));
        assert!(loads(b"a.").unwrap_err().contains("stack underflow"));
        assert!(loads(b"").is_err());
    }
}
