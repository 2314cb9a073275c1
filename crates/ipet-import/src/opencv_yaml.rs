//! A strict reader for the subset of OpenCV FileStorage YAML that calibration files use
//! (EasyMocap's `intri.yml` / `extri.yml`, `cv2.FileStorage` output). It is not a YAML parser.
//!
//! The subset, line by line (`\n` or `\r\n` line ends, UTF-8, an optional BOM):
//!
//! - The first line that is not blank is `%YAML:1.x` (or `%YAML 1.x`); the next may be `---`.
//! - Blank lines and lines whose first non-space character is `#` are ignored anywhere. There
//!   are no comments after values.
//! - Every other line without indentation is a top-level entry `key: value`, with `key` made of
//!   ASCII letters, digits, `_`, `-` and `.`, unique in the file. Indentation is spaces only.
//! - `value` is one of:
//!   - `!!opencv-matrix`, followed by indented lines `rows: R`, `cols: C`, `dt: T` and
//!     `data: [ v, v, ... ]`, each exactly once, any order; `R, C >= 1`; `T` one of the
//!     single-channel codes `u c w s i f d` (optionally quoted); `data` holds exactly `R * C`
//!     finite numbers in row-major order and may continue over further indented lines up to
//!     its `]` (OpenCV wraps long rows). `.Nan`/`.Inf` are rejected.
//!   - a scalar on the same line: a number or word, or a `"double"` / `'single'` quoted string;
//!   - nothing, followed by indented `- item` lines (a block list of scalars);
//!   - `[ item, item, ... ]`, a flow list of scalars, possibly over several lines.
//! - Anything else (nested mappings, `{...}`, other `!!` tags, anchors, multi-document files)
//!   is an error naming the line.

use super::input_err;
use crate::ImportError;
use std::path::Path;

/// A top-level value.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Node {
    /// `!!opencv-matrix`, row-major.
    Matrix {
        rows: usize,
        cols: usize,
        data: Vec<f64>,
    },
    /// A scalar, as text (quotes removed).
    Scalar(String),
    /// A list of scalars.
    List(Vec<String>),
}

/// One `key: value` entry and the line it starts on.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Entry {
    pub key: String,
    pub line: usize,
    pub value: Node,
}

/// A parsed file.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Doc {
    pub entries: Vec<Entry>,
}

impl Doc {
    pub fn get(&self, key: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| e.key == key)
    }
}

struct Line<'a> {
    no: usize,
    indent: usize,
    text: &'a str,
}

/// Parse the subset; errors are `path: line N: ...`.
pub(crate) fn parse(text: &str, path: &Path) -> Result<Doc, ImportError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let err = |no: usize, m: String| input_err(path, format!("line {no}: {m}"));
    let mut lines: Vec<Line> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let raw = raw.strip_suffix('\r').unwrap_or(raw);
        let body = raw.trim_start_matches(' ');
        if body.trim().is_empty() || body.starts_with('#') {
            continue;
        }
        if body.starts_with('\t') {
            return Err(err(
                i + 1,
                "tab in the indentation; YAML indents with spaces".into(),
            ));
        }
        lines.push(Line {
            no: i + 1,
            indent: raw.len() - body.len(),
            text: body.trim_end(),
        });
    }
    let mut pos = 0;
    match lines.first() {
        Some(l)
            if l.indent == 0
                && (l.text.starts_with("%YAML:1.") || l.text.starts_with("%YAML 1.")) =>
        {
            pos += 1
        }
        Some(l) => {
            return Err(err(
                l.no,
                format!(
                "expected the header `%YAML:1.0` of an OpenCV FileStorage YAML file, found `{}`",
                short(l.text)
            ),
            ))
        }
        None => {
            return Err(input_err(
                path,
                "empty file; expected OpenCV FileStorage YAML (`%YAML:1.0`)",
            ))
        }
    }
    if lines.get(pos).is_some_and(|l| l.text == "---") {
        pos += 1;
    }
    let mut entries: Vec<Entry> = Vec::new();
    while pos < lines.len() {
        let l = &lines[pos];
        if l.indent != 0 {
            return Err(err(
                l.no,
                "unexpected indented line; expected a top-level `key: value`".into(),
            ));
        }
        if l.text == "---" || l.text.starts_with("%YAML") {
            return Err(err(
                l.no,
                "a second YAML document; one document per file".into(),
            ));
        }
        let (key, rest) = split_key(l.text).ok_or_else(|| {
            err(
                l.no,
                format!("expected `key: value`, found `{}`", short(l.text)),
            )
        })?;
        if let Some(prev) = entries.iter().find(|e| e.key == key) {
            return Err(err(
                l.no,
                format!("key `{key}` appears twice (first on line {})", prev.line),
            ));
        }
        let no = l.no;
        pos += 1;
        let value = if let Some(tag_rest) = rest.strip_prefix("!!opencv-matrix") {
            if !tag_rest.trim().is_empty() {
                return Err(err(
                    no,
                    format!(
                        "unexpected `{}` after !!opencv-matrix",
                        short(tag_rest.trim())
                    ),
                ));
            }
            matrix(&lines, &mut pos, key, no, &err)?
        } else if rest.is_empty() {
            block_list(&lines, &mut pos, key, no, &err)?
        } else if rest.starts_with('[') {
            let items = flow(&lines, &mut pos, no, rest, &err)?;
            Node::List(items.into_iter().map(|(s, _)| s).collect())
        } else if rest.starts_with('{')
            || rest.starts_with("!!")
            || rest.starts_with('&')
            || rest.starts_with('*')
            || rest.starts_with('|')
            || rest.starts_with('>')
        {
            return Err(err(
                no,
                format!(
                    "`{key}`: `{}` is outside the YAML subset read here (OpenCV matrices, scalars, lists)",
                    short(rest)
                ),
            ));
        } else {
            Node::Scalar(scalar(rest).map_err(|m| err(no, format!("`{key}`: {m}")))?)
        };
        if let Some(next) = lines.get(pos) {
            if next.indent > 0 {
                return Err(err(
                    next.no,
                    format!("unexpected indented line after `{key}`; nested mappings are not read"),
                ));
            }
        }
        entries.push(Entry {
            key: key.to_string(),
            line: no,
            value,
        });
    }
    Ok(Doc { entries })
}

/// `key: rest` with a valid key; `rest` trimmed.
fn split_key(text: &str) -> Option<(&str, &str)> {
    let colon = text.find(':')?;
    let (key, rest) = (&text[..colon], &text[colon + 1..]);
    if key.is_empty()
        || !key
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
        || !(rest.is_empty() || rest.starts_with(' '))
    {
        return None;
    }
    Some((key, rest.trim()))
}

type ErrFn<'a> = dyn Fn(usize, String) -> ImportError + 'a;

fn matrix(
    lines: &[Line],
    pos: &mut usize,
    key: &str,
    no: usize,
    err: &ErrFn,
) -> Result<Node, ImportError> {
    let mut rows: Option<usize> = None;
    let mut cols: Option<usize> = None;
    let mut dt: Option<String> = None;
    let mut data: Option<Vec<(String, usize)>> = None;
    while let Some(l) = lines.get(*pos) {
        if l.indent == 0 {
            break;
        }
        let (sub, rest) = split_key(l.text).ok_or_else(|| {
            err(
                l.no,
                format!(
                    "`{key}`: expected `rows:`, `cols:`, `dt:` or `data:`, found `{}`",
                    short(l.text)
                ),
            )
        })?;
        let line_no = l.no;
        *pos += 1;
        let dup = || err(line_no, format!("`{key}`: `{sub}` appears twice"));
        match sub {
            "rows" | "cols" => {
                let n: usize = rest.parse().ok().filter(|&n| n >= 1).ok_or_else(|| {
                    err(
                        line_no,
                        format!("`{key}`: {sub} `{}` is not a positive integer", short(rest)),
                    )
                })?;
                let slot = if sub == "rows" { &mut rows } else { &mut cols };
                if slot.replace(n).is_some() {
                    return Err(dup());
                }
            }
            "dt" => {
                let t = rest.trim_matches('"').trim_matches('\'');
                if !matches!(t, "u" | "c" | "w" | "s" | "i" | "f" | "d") {
                    return Err(err(
                        line_no,
                        format!(
                            "`{key}`: dt `{}` is not a single-channel type (u c w s i f d)",
                            short(rest)
                        ),
                    ));
                }
                if dt.replace(t.to_string()).is_some() {
                    return Err(dup());
                }
            }
            "data" => {
                if !rest.starts_with('[') {
                    return Err(err(
                        line_no,
                        format!("`{key}`: data must be a list `[ ... ]`"),
                    ));
                }
                let items = flow(lines, pos, line_no, rest, err)?;
                if data.replace(items).is_some() {
                    return Err(dup());
                }
            }
            other => {
                return Err(err(
                    line_no,
                    format!(
                        "`{key}`: unknown matrix field `{other}` (expected rows, cols, dt, data)"
                    ),
                ))
            }
        }
    }
    let missing = |f: &str| err(no, format!("`{key}`: the !!opencv-matrix has no `{f}`"));
    let rows = rows.ok_or_else(|| missing("rows"))?;
    let cols = cols.ok_or_else(|| missing("cols"))?;
    dt.ok_or_else(|| missing("dt"))?;
    let data = data.ok_or_else(|| missing("data"))?;
    if data.len() != rows * cols {
        return Err(err(
            no,
            format!(
                "`{key}`: data has {} numbers, but rows x cols = {rows} x {cols} = {}",
                data.len(),
                rows * cols
            ),
        ));
    }
    let mut vals = Vec::with_capacity(data.len());
    for (i, (s, l)) in data.iter().enumerate() {
        let v: f64 = s
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or_else(|| {
                err(
                    *l,
                    format!("`{key}`: data[{i}] `{}` is not a finite number", short(s)),
                )
            })?;
        vals.push(v);
    }
    Ok(Node::Matrix {
        rows,
        cols,
        data: vals,
    })
}

fn block_list(
    lines: &[Line],
    pos: &mut usize,
    key: &str,
    no: usize,
    err: &ErrFn,
) -> Result<Node, ImportError> {
    let mut items = Vec::new();
    while let Some(l) = lines.get(*pos) {
        if l.indent == 0 {
            break;
        }
        let Some(item) = l
            .text
            .strip_prefix('-')
            .filter(|r| r.is_empty() || r.starts_with(' '))
        else {
            return Err(err(
                l.no,
                format!("`{key}`: expected a list item `- value`; nested mappings are not read"),
            ));
        };
        items.push(scalar(item.trim()).map_err(|m| err(l.no, format!("`{key}`: {m}")))?);
        *pos += 1;
    }
    if items.is_empty() {
        return Err(err(no, format!("`{key}` has no value")));
    }
    Ok(Node::List(items))
}

/// The items of a flow list starting at `first` (which begins with `[`), continuing over the
/// following indented lines up to the closing `]`; each item with its line.
fn flow(
    lines: &[Line],
    pos: &mut usize,
    no: usize,
    first: &str,
    err: &ErrFn,
) -> Result<Vec<(String, usize)>, ImportError> {
    let mut items: Vec<(String, usize)> = Vec::new();
    let mut cur = String::new();
    let mut cur_line = no;
    let mut quote: Option<char> = None;
    let mut text = &first[1..];
    let mut line_no = no;
    let mut saw_sep = false;
    loop {
        for (i, c) in text.char_indices() {
            match (quote, c) {
                (Some(q), c) if c == q => {
                    quote = None;
                    cur.push(c);
                }
                (Some(_), c) => cur.push(c),
                (None, '"') | (None, '\'') => {
                    quote = Some(c);
                    if cur.trim().is_empty() {
                        cur_line = line_no;
                    }
                    cur.push(c);
                }
                (None, ',') | (None, ']') => {
                    let item = cur.trim();
                    if item.is_empty() {
                        if c == ',' || saw_sep {
                            return Err(err(line_no, "empty item in a `[ ... ]` list".into()));
                        }
                    } else {
                        let v = scalar(item).map_err(|m| err(cur_line, m))?;
                        items.push((v, cur_line));
                    }
                    cur.clear();
                    saw_sep = c == ',';
                    if c == ']' {
                        let after = text[i + 1..].trim();
                        if !after.is_empty() {
                            return Err(err(
                                line_no,
                                format!("unexpected `{}` after `]`", short(after)),
                            ));
                        }
                        return Ok(items);
                    }
                }
                (None, '[') | (None, '{') => {
                    return Err(err(line_no, "nested lists or mappings are not read".into()))
                }
                (None, c) => {
                    if cur.trim().is_empty() && !c.is_whitespace() {
                        cur_line = line_no;
                    }
                    cur.push(c);
                }
            }
        }
        if quote.is_some() {
            return Err(err(
                line_no,
                "a quoted string does not end on its line".into(),
            ));
        }
        cur.push(' ');
        match lines.get(*pos) {
            Some(l) if l.indent > 0 => {
                line_no = l.no;
                text = l.text;
                *pos += 1;
            }
            _ => return Err(err(no, "`[` is never closed by `]`".into())),
        }
    }
}

/// A scalar: `"..."` (with `\"`, `\\`), `'...'` (with `''`), or bare text.
fn scalar(s: &str) -> Result<String, String> {
    if let Some(inner) = s.strip_prefix('"') {
        let mut out = String::new();
        let mut chars = inner.chars();
        while let Some(c) = chars.next() {
            match c {
                '\\' => match chars.next() {
                    Some('"') => out.push('"'),
                    Some('\\') => out.push('\\'),
                    Some(o) => return Err(format!("unsupported escape `\\{o}` in `{}`", short(s))),
                    None => return Err(format!("unterminated string `{}`", short(s))),
                },
                '"' => {
                    return if chars.as_str().trim().is_empty() {
                        Ok(out)
                    } else {
                        Err(format!("unexpected text after the string `{}`", short(s)))
                    }
                }
                c => out.push(c),
            }
        }
        Err(format!("unterminated string `{}`", short(s)))
    } else if let Some(inner) = s.strip_prefix('\'') {
        let mut out = String::new();
        let mut chars = inner.chars().peekable();
        while let Some(c) = chars.next() {
            if c == '\'' {
                if chars.peek() == Some(&'\'') {
                    chars.next();
                    out.push('\'');
                } else if chars.collect::<String>().trim().is_empty() {
                    return Ok(out);
                } else {
                    return Err(format!("unexpected text after the string `{}`", short(s)));
                }
            } else {
                out.push(c);
            }
        }
        Err(format!("unterminated string `{}`", short(s)))
    } else if s.contains(": ") || s.starts_with("- ") {
        Err(format!(
            "`{}` is outside the YAML subset read here",
            short(s)
        ))
    } else {
        Ok(s.to_string())
    }
}

fn short(s: &str) -> String {
    if s.chars().count() > 40 {
        format!("{}...", s.chars().take(40).collect::<String>())
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(text: &str) -> Result<Doc, String> {
        parse(text, Path::new("x.yml")).map_err(|e| e.to_string())
    }

    #[test]
    fn import_yaml_subset_opencv_and_easymocap_styles() {
        // cv2.FileStorage style: 3-space indent, wrapped data, `0.` numbers.
        let cv = "%YAML:1.0\n---\nnames:\n   - \"01\"\n   - '0''2'\nK_01: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1.1519e+03, 0., 9.5950e+02, 0., 1.1519e+03,\n       5.3950e+02, 0., 0., 1. ]\n# comment\n\nH_01: 1080\nflow: [ a, \"b, c\" ]\n";
        let d = p(cv).unwrap();
        assert_eq!(d.entries.len(), 4);
        assert_eq!(
            d.get("names").unwrap().value,
            Node::List(vec!["01".into(), "0'2".into()])
        );
        assert_eq!(
            d.get("K_01").unwrap().value,
            Node::Matrix {
                rows: 3,
                cols: 3,
                data: vec![1151.9, 0.0, 959.5, 0.0, 1151.9, 539.5, 0.0, 0.0, 1.0]
            }
        );
        assert_eq!(d.get("K_01").unwrap().line, 6);
        assert_eq!(d.get("H_01").unwrap().value, Node::Scalar("1080".into()));
        assert_eq!(
            d.get("flow").unwrap().value,
            Node::List(vec!["a".into(), "b, c".into()])
        );
        // EasyMocap's own writer: CRLF, 2-space indent.
        let em = "%YAML:1.0\r\n---\r\nR_1: !!opencv-matrix\r\n  rows: 3\r\n  cols: 1\r\n  dt: d\r\n  data: [0.100000, -0.200000, 0.300000]\r\n";
        let d = p(em).unwrap();
        assert_eq!(
            d.get("R_1").unwrap().value,
            Node::Matrix {
                rows: 3,
                cols: 1,
                data: vec![0.1, -0.2, 0.3]
            }
        );
    }

    #[test]
    fn import_yaml_subset_errors_name_the_line() {
        let cases = [
            ("K: 1\n", "x.yml: line 1: expected the header `%YAML:1.0` of an OpenCV FileStorage YAML file, found `K: 1`"),
            ("%YAML:1.0\nK: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [1, 2, 3]\n", "x.yml: line 2: `K`: data has 3 numbers, but rows x cols = 3 x 3 = 9"),
            ("%YAML:1.0\nK: !!opencv-matrix\n  rows: 1\n  cols: 2\n  dt: d\n  data: [1, .Nan]\n", "x.yml: line 6: `K`: data[1] `.Nan` is not a finite number"),
            ("%YAML:1.0\nK: !!opencv-matrix\n  rows: 1\n  cols: 2\n  dt: 3f\n  data: [1, 2]\n", "x.yml: line 5: `K`: dt `3f` is not a single-channel type (u c w s i f d)"),
            ("%YAML:1.0\nK: !!opencv-matrix\n  rows: 1\n  cols: 2\n  data: [1, 2]\n", "x.yml: line 2: `K`: the !!opencv-matrix has no `dt`"),
            ("%YAML:1.0\nK: !!opencv-matrix\n  rows: 1\n  cols: 2\n  dt: d\n  data: [1,\n  2\n", "x.yml: line 6: `[` is never closed by `]`"),
            ("%YAML:1.0\nA: 1\nA: 2\n", "x.yml: line 3: key `A` appears twice (first on line 2)"),
            ("%YAML:1.0\nA:\n  b: 1\n", "x.yml: line 3: `A`: expected a list item `- value`; nested mappings are not read"),
            ("%YAML:1.0\nA: 1\n  b: 1\n", "x.yml: line 3: unexpected indented line after `A`; nested mappings are not read"),
            ("%YAML:1.0\nA:\nB: 2\n", "x.yml: line 2: `A` has no value"),
            ("%YAML:1.0\nA: {a: 1}\n", "x.yml: line 2: `A`: `{a: 1}` is outside the YAML subset read here (OpenCV matrices, scalars, lists)"),
            ("%YAML:1.0\n\tA: 1\n", "x.yml: line 2: tab in the indentation; YAML indents with spaces"),
        ];
        for (text, msg) in cases {
            assert_eq!(p(text).unwrap_err(), msg, "{text:?}");
        }
    }
}
