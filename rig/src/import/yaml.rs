//! The block YAML that ROS's camera_calibration_parsers writes, and no
//! more: `key: scalar`, `key:` over a block of `- scalar` items (at the
//! key's indentation or deeper), `key:` over a deeper block of keys.
//! Anything else (flow style, anchors, multi-line scalars) is refused by
//! line. A YAML crate for one importer's fixed format would add its build
//! time to every first build.

use std::collections::BTreeMap;

#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    Scalar(String),
    List(Vec<String>),
    Map(BTreeMap<String, Value>),
}

impl Value {
    pub fn get(&self, key: &str) -> Option<&Value> {
        match self {
            Value::Map(m) => m.get(key),
            _ => None,
        }
    }
    pub fn scalar(&self) -> Option<&str> {
        match self {
            Value::Scalar(s) => Some(s),
            _ => None,
        }
    }
    pub fn list(&self) -> Option<&[String]> {
        match self {
            Value::List(l) => Some(l),
            _ => None,
        }
    }
}

struct Line<'a> {
    n: usize,
    indent: usize,
    text: &'a str,
}

/// Parses a document; the error names the line.
pub fn parse(text: &str) -> Result<Value, String> {
    let lines: Vec<Line> = text
        .lines()
        .enumerate()
        .filter_map(|(i, l)| {
            let t = l.trim_end();
            let body = t.trim_start();
            if body.is_empty()
                || body.starts_with('#')
                || (i == 0 && body.starts_with('%'))
                || body == "---"
            {
                return None;
            }
            Some(Line {
                n: i + 1,
                indent: t.len() - body.len(),
                text: body,
            })
        })
        .collect();
    if let Some(l) = lines.iter().find(|l| l.text.contains('\t')) {
        return Err(format!("line {}: a tab", l.n));
    }
    let mut i = 0;
    let indent = lines.first().map_or(0, |l| l.indent);
    let v = map(&lines, &mut i, indent)?;
    match lines.get(i) {
        Some(l) => Err(format!(
            "line {}: not at the indentation of a key above it",
            l.n
        )),
        None => Ok(v),
    }
}

fn map(lines: &[Line], i: &mut usize, indent: usize) -> Result<Value, String> {
    let mut out = BTreeMap::new();
    while let Some(l) = lines.get(*i) {
        if l.indent != indent || l.text.starts_with("- ") || l.text == "-" {
            break;
        }
        let (key, rest) = l
            .text
            .split_once(':')
            .ok_or_else(|| format!("line {}: not `key: value`", l.n))?;
        let key = key.trim();
        let rest = rest.trim();
        if key.is_empty() || key.contains(['{', '[', '&', '*', '"', '\'']) {
            return Err(format!(
                "line {}: a key this reader does not take: {key:?}",
                l.n
            ));
        }
        *i += 1;
        let value = if !rest.is_empty() {
            if rest.starts_with(['{', '[', '&', '*', '|', '>']) {
                return Err(format!(
                    "line {}: flow or block scalars are not read: {rest:?}",
                    l.n
                ));
            }
            Value::Scalar(unquote(rest).to_string())
        } else {
            match lines.get(*i) {
                Some(next) if next.text.starts_with("- ") && next.indent >= indent => {
                    let at = next.indent;
                    let mut items = Vec::new();
                    while let Some(it) = lines.get(*i) {
                        if it.indent != at || !it.text.starts_with("- ") {
                            break;
                        }
                        let item = it.text[2..].trim();
                        if item.is_empty() || item.contains(": ") || item.starts_with(['{', '[']) {
                            return Err(format!(
                                "line {}: a list item this reader does not take",
                                it.n
                            ));
                        }
                        items.push(unquote(item).to_string());
                        *i += 1;
                    }
                    Value::List(items)
                }
                Some(next) if next.indent > indent => map(lines, i, next.indent)?,
                _ => Value::Scalar(String::new()),
            }
        };
        if out.insert(key.to_string(), value).is_some() {
            return Err(format!("line {}: `{key}` given twice", l.n));
        }
    }
    Ok(Value::Map(out))
}

fn unquote(s: &str) -> &str {
    let s = s.trim();
    for q in ['"', '\''] {
        if let Some(inner) = s.strip_prefix(q).and_then(|r| r.strip_suffix(q)) {
            return inner;
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_camera_calibration_file_reads_and_anything_else_is_refused_by_line() {
        let v = parse(
            "camera_matrix:\n  cols: 3\n  data:\n  - 1.5\n  - -0.25\n  rows: 3\ncamera_name: 22276213\ntranslation:\n- -1.18\n- 4.5\n",
        )
        .unwrap();
        assert_eq!(
            v.get("camera_matrix")
                .unwrap()
                .get("data")
                .unwrap()
                .list()
                .unwrap(),
            ["1.5", "-0.25"]
        );
        assert_eq!(v.get("camera_name").unwrap().scalar(), Some("22276213"));
        assert_eq!(
            v.get("translation").unwrap().list().unwrap(),
            ["-1.18", "4.5"]
        );
        assert_eq!(
            parse("a: [1, 2]\n").unwrap_err(),
            "line 1: flow or block scalars are not read: \"[1, 2]\""
        );
        assert_eq!(
            parse("a: 1\na: 2\n").unwrap_err(),
            "line 2: `a` given twice"
        );
        assert!(parse("a:\n  b: 1\n c: 2\n")
            .unwrap_err()
            .starts_with("line 3"));
    }
}
