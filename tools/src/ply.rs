//! Minimal PLY support, independent of the root crate's io module: a writer
//! for `binary_little_endian` vertex elements with `double` properties, and a
//! reader for any PLY (ascii or binary, either byte order, any scalar type
//! including the non-standard `int64`/`uint64`,
//! list properties skipped) that returns the `vertex` element's scalar
//! properties as `f64` columns.

use std::io::Write;
use std::path::Path;

use anyhow::{bail, Context, Result};

/// Named `f64` columns of the `vertex` element.
#[derive(Clone, Debug, Default)]
pub struct Columns {
    pub names: Vec<String>,
    pub data: Vec<Vec<f64>>,
    pub comments: Vec<String>,
}

impl Columns {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.data.first().map_or(0, |c| c.len())
    }

    /// True if there is no row.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The column called `name`.
    pub fn get(&self, name: &str) -> Option<&[f64]> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| self.data[i].as_slice())
    }

    /// Points from the three columns `x`, `y`, `z` named `prefix` + axis.
    pub fn points(&self, prefix: &str) -> Result<Vec<[f64; 3]>> {
        let col = |a: &str| {
            let n = format!("{prefix}{a}");
            self.get(&n)
                .with_context(|| format!("no vertex property {n:?} (have {:?})", self.names))
        };
        let (x, y, z) = (col("x")?, col("y")?, col("z")?);
        Ok((0..x.len()).map(|i| [x[i], y[i], z[i]]).collect())
    }
}

/// Writes a `binary_little_endian` PLY with one `vertex` element whose
/// properties are `double`s named `names`, one column each (equal lengths).
pub fn write_f64(path: &Path, names: &[&str], cols: &[&[f64]], comments: &[String]) -> Result<()> {
    if names.len() != cols.len() {
        bail!("{} names for {} columns", names.len(), cols.len());
    }
    let n = cols.first().map_or(0, |c| c.len());
    if cols.iter().any(|c| c.len() != n) {
        bail!("columns of unequal length");
    }
    let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
    let mut head = String::from("ply\nformat binary_little_endian 1.0\n");
    for c in comments {
        for l in c.lines() {
            head.push_str(&format!("comment {l}\n"));
        }
    }
    head.push_str(&format!("element vertex {n}\n"));
    for name in names {
        head.push_str(&format!("property double {name}\n"));
    }
    head.push_str("end_header\n");
    let ctx = || format!("writing {}", path.display());
    w.write_all(head.as_bytes()).with_context(ctx)?;
    let mut row = Vec::with_capacity(cols.len() * 8);
    for i in 0..n {
        row.clear();
        for c in cols {
            row.extend_from_slice(&c[i].to_le_bytes());
        }
        w.write_all(&row).with_context(ctx)?;
    }
    w.flush().with_context(ctx)
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Ty {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl Ty {
    fn parse(s: &str) -> Result<Ty> {
        Ok(match s {
            "char" | "int8" => Ty::I8,
            "uchar" | "uint8" => Ty::U8,
            "short" | "int16" => Ty::I16,
            "ushort" | "uint16" => Ty::U16,
            "int" | "int32" => Ty::I32,
            "uint" | "uint32" => Ty::U32,
            "int64" | "long" => Ty::I64,
            "uint64" | "ulong" => Ty::U64,
            "float" | "float32" => Ty::F32,
            "double" | "float64" => Ty::F64,
            _ => bail!("unknown PLY type {s:?}"),
        })
    }
    fn size(self) -> usize {
        match self {
            Ty::I8 | Ty::U8 => 1,
            Ty::I16 | Ty::U16 => 2,
            Ty::I32 | Ty::U32 | Ty::F32 => 4,
            Ty::I64 | Ty::U64 | Ty::F64 => 8,
        }
    }
    fn read(self, b: &[u8], le: bool) -> f64 {
        macro_rules! rd {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                if le {
                    <$t>::from_le_bytes(a) as f64
                } else {
                    <$t>::from_be_bytes(a) as f64
                }
            }};
        }
        match self {
            Ty::I8 => b[0] as i8 as f64,
            Ty::U8 => b[0] as f64,
            Ty::I16 => rd!(i16, 2),
            Ty::U16 => rd!(u16, 2),
            Ty::I32 => rd!(i32, 4),
            Ty::U32 => rd!(u32, 4),
            Ty::I64 => rd!(i64, 8),
            Ty::U64 => rd!(u64, 8),
            Ty::F32 => rd!(f32, 4),
            Ty::F64 => rd!(f64, 8),
        }
    }
}

#[derive(Debug)]
enum Prop {
    Scalar(String, Ty),
    List(Ty, Ty),
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Prop>,
}

#[derive(Clone, Copy, PartialEq)]
enum Format {
    Ascii,
    Le,
    Be,
}

/// Reads the `vertex` element of a PLY file.
pub fn read(path: &Path) -> Result<Columns> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    parse(&bytes).with_context(|| format!("parsing PLY file {}", path.display()))
}

/// Parses PLY bytes; see [`read`].
pub fn parse(bytes: &[u8]) -> Result<Columns> {
    if !(bytes.starts_with(b"ply\n") || bytes.starts_with(b"ply\r\n")) {
        bail!("not a PLY file (no 'ply' magic line)");
    }
    // Header: lines up to and including "end_header".
    let mut pos = 0;
    let mut lines = Vec::new();
    loop {
        let rest = &bytes[pos..];
        let nl = rest
            .iter()
            .position(|&b| b == b'\n')
            .context("header has no end_header line")?;
        let line = std::str::from_utf8(&rest[..nl])
            .context("header is not UTF-8")?
            .trim_end_matches('\r')
            .to_string();
        pos += nl + 1;
        if line.trim() == "end_header" {
            break;
        }
        lines.push(line);
    }
    if lines.first().map(|l| l.trim()) != Some("ply") {
        bail!("not a PLY file (no 'ply' magic)");
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut comments = Vec::new();
    for l in &lines[1..] {
        let t: Vec<&str> = l.split_whitespace().collect();
        match t.first().copied() {
            Some("format") => {
                format = Some(match t.get(1).copied() {
                    Some("ascii") => Format::Ascii,
                    Some("binary_little_endian") => Format::Le,
                    Some("binary_big_endian") => Format::Be,
                    other => bail!("unknown PLY format {other:?}"),
                })
            }
            Some("comment") => comments.push(l.trim_start()[7..].trim().to_string()),
            Some("obj_info") | None => {}
            Some("element") => {
                if t.len() < 3 {
                    bail!("malformed element line {l:?}");
                }
                let count = t[2]
                    .parse()
                    .with_context(|| format!("bad element count in {l:?}"))?;
                elements.push(Element {
                    name: t[1].to_string(),
                    count,
                    props: Vec::new(),
                });
            }
            Some("property") => {
                let e = elements
                    .last_mut()
                    .with_context(|| format!("property before any element: {l:?}"))?;
                if t.get(1) == Some(&"list") {
                    if t.len() < 5 {
                        bail!("malformed list property {l:?}");
                    }
                    e.props.push(Prop::List(Ty::parse(t[2])?, Ty::parse(t[3])?));
                } else {
                    if t.len() < 3 {
                        bail!("malformed property {l:?}");
                    }
                    e.props
                        .push(Prop::Scalar(t[2].to_string(), Ty::parse(t[1])?));
                }
            }
            Some(other) => bail!("unknown header keyword {other:?}"),
        }
    }
    let format = format.context("header has no format line")?;
    let body = &bytes[pos..];
    let mut ascii_tokens = if format == Format::Ascii {
        Some(
            std::str::from_utf8(body)
                .context("ascii body is not UTF-8")?
                .split_ascii_whitespace(),
        )
    } else {
        None
    };
    let le = format == Format::Le;
    let mut off = 0usize;
    for e in &elements {
        let is_vertex = e.name == "vertex";
        let mut out = Columns {
            comments: comments.clone(),
            ..Default::default()
        };
        if is_vertex {
            for p in &e.props {
                if let Prop::Scalar(n, _) = p {
                    out.names.push(n.clone());
                    out.data.push(Vec::with_capacity(e.count));
                }
            }
        }
        for row in 0..e.count {
            let mut col = 0;
            for p in &e.props {
                match p {
                    Prop::Scalar(_, ty) => {
                        let v = if let Some(tok) = ascii_tokens.as_mut() {
                            let s = tok
                                .next()
                                .with_context(|| format!("{} {row}: file ends", e.name))?;
                            s.parse::<f64>()
                                .with_context(|| format!("{} {row}: bad number {s:?}", e.name))?
                        } else {
                            let b = body
                                .get(off..off + ty.size())
                                .with_context(|| format!("{} {row}: file ends", e.name))?;
                            off += ty.size();
                            ty.read(b, le)
                        };
                        if is_vertex {
                            out.data[col].push(v);
                            col += 1;
                        }
                    }
                    Prop::List(cty, ity) => {
                        // Skipped: only the vertex element's scalars are kept.
                        if let Some(tok) = ascii_tokens.as_mut() {
                            let s = tok
                                .next()
                                .with_context(|| format!("{} {row}: file ends", e.name))?;
                            let n: usize = s.parse().with_context(|| {
                                format!("{} {row}: bad list count {s:?}", e.name)
                            })?;
                            for _ in 0..n {
                                tok.next()
                                    .with_context(|| format!("{} {row}: file ends", e.name))?;
                            }
                        } else {
                            let b = body
                                .get(off..off + cty.size())
                                .with_context(|| format!("{} {row}: file ends", e.name))?;
                            off += cty.size();
                            let n = cty.read(b, le);
                            if n.is_nan() || n < 0.0 {
                                bail!("{} {row}: negative list count", e.name);
                            }
                            off += n as usize * ity.size();
                        }
                    }
                }
            }
        }
        if is_vertex {
            return Ok(out);
        }
    }
    bail!("no vertex element")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_binary() {
        let dir = std::env::temp_dir().join(format!("msdn-ply-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.ply");
        let x = [1.0, -2.5, 1.0 / 3.0];
        let y = [0.0, 1e-300, 7.0];
        write_f64(&p, &["x", "y"], &[&x, &y], &["hello".into()]).unwrap();
        let c = read(&p).unwrap();
        assert_eq!(c.names, vec!["x", "y"]);
        assert_eq!(c.get("x").unwrap(), &x);
        assert_eq!(c.get("y").unwrap(), &y);
        assert_eq!(c.comments, vec!["hello"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn ascii_and_mixed_types() {
        let text = "ply\r\nformat ascii 1.0\r\nelement vertex 2\r\nproperty float x\r\n\
                    property list uchar int idx\r\nproperty uchar red\r\nelement face 1\r\n\
                    property list uchar int vertex_indices\r\nend_header\r\n\
                    0.5 2 7 8 255\n1.5 0 3\n3 0 1 1\n";
        let c = parse(text.as_bytes()).unwrap();
        assert_eq!(c.names, vec!["x", "red"]);
        assert_eq!(c.get("x").unwrap(), &[0.5, 1.5]);
        assert_eq!(c.get("red").unwrap(), &[255.0, 3.0]);
    }

    #[test]
    fn big_endian_float_after_other_element() {
        let mut b =
            b"ply\nformat binary_big_endian 1.0\nelement cam 1\nproperty list uchar short v\n\
                      element vertex 1\nproperty float x\nproperty short s\nproperty uint64 seg\nend_header\n"
                .to_vec();
        b.push(2);
        b.extend_from_slice(&[0, 1, 0, 2]);
        b.extend_from_slice(&2.25f32.to_be_bytes());
        b.extend_from_slice(&(-3i16).to_be_bytes());
        b.extend_from_slice(&(1u64 << 40).to_be_bytes());
        let c = parse(&b).unwrap();
        assert_eq!(c.get("seg").unwrap(), &[(1u64 << 40) as f64]);
        assert_eq!(c.get("x").unwrap(), &[2.25]);
        assert_eq!(c.get("s").unwrap(), &[-3.0]);
        assert!(parse(&b[..b.len() - 1]).is_err());
    }
}
