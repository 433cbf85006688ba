//! The CSV files `gonio fit` and `gonio eval` read: the header found past a
//! byte-order mark, comments and blank lines, and every cell they use checked
//! against its column's domain, with errors naming the file, line and column.

use std::path::Path;

use anyhow::Result;

use crate::domain::Interval;
use crate::error::UsageError;

/// The geometry columns, degrees.
pub const GEOMETRY: [&str; 4] = ["theta_i_deg", "phi_i_deg", "theta_o_deg", "phi_o_deg"];

/// Other spellings of a column, read in any case: each canonical name (read as
/// written) with the names a foreign file may give it instead.
pub const SPELLINGS: [(&str, &[&str]); 9] = [
    (
        "theta_i_deg",
        &["theta_i", "thetai", "theta_in", "theta_l", "incidence_deg"],
    ),
    ("phi_i_deg", &["phi_i", "phii", "phi_in", "phi_l"]),
    ("theta_o_deg", &["theta_o", "thetao", "theta_out", "theta_v", "theta_r"]),
    ("phi_o_deg", &["phi_o", "phio", "phi_out", "phi_v", "phi_r"]),
    ("brdf_Y_sr", &["f_r", "fr", "f_r_sr", "brdf"]),
    ("theta_s_deg", &["theta_s", "thetas", "scatter_deg"]),
    ("phi_s_deg", &["phi_s", "phis"]),
    ("brdf_sr", &["brdf_1_sr"]),
    ("cc_brdf_sr", &["cc_brdf", "ccbrdf", "cc-brdf", "cosine_corrected_brdf"]),
];

/// The canonical name of column `name`: itself if canonical, else the one it is a
/// spelling of (in any case), else itself.
pub fn canonical(name: &str) -> &str {
    if SPELLINGS.iter().any(|(c, _)| *c == name) {
        return name;
    }
    SPELLINGS
        .iter()
        .find(|(c, other)| c.eq_ignore_ascii_case(name) || other.iter().any(|o| o.eq_ignore_ascii_case(name)))
        .map_or(name, |(c, _)| c)
}

/// The domain of a column's cells, and whether NaN is allowed as a value that was
/// not measured (the sweep writes NaN for a point it could not reduce; such rows
/// are left out of a fit and counted).
fn domain(column: &str) -> Option<(Interval, bool)> {
    Some(match column {
        "theta_i_deg" | "theta_o_deg" => (Interval::closed(0.0, 90.0), false),
        // A scatter angle may be signed: negative on the source's side of the normal.
        "theta_s_deg" => (Interval::closed(-90.0, 90.0), false),
        "phi_i_deg" | "phi_o_deg" | "phi_s_deg" | "orientation_deg" => (Interval::closed(-360.0, 360.0), false),
        // f_r up to 10⁶ sr⁻¹ (a mirror-like lobe peaks near 10⁴); Y = 100 π f_r.
        // Slightly negative values are measurement noise, left out of a fit.
        "brdf_Y_sr" | "brdf_sr" | "cc_brdf_sr" => (Interval::closed(-1e6, 1e6), true),
        "X" | "Y" | "Z" => (Interval::closed(-1e8, 1e8), true),
        _ => return None,
    })
}

/// `text` without the UTF-8 byte-order mark spreadsheets put at its start.
pub fn without_bom(text: &str) -> &str {
    text.strip_prefix('\u{feff}').unwrap_or(text)
}

/// The cells of a CSV row, split at its commas and trimmed of white space.
/// The row is scanned as bytes (a comma is one byte in UTF-8, so each cell is
/// still text), and [`trim`] is mostly ASCII's: `str::split` and `str::trim`
/// were a fifth of a large file's reading.
pub fn cells(row: &str) -> impl Iterator<Item = &str> {
    let mut rest = Some(row);
    std::iter::from_fn(move || {
        let text = rest?;
        let (cell, after) = match text.as_bytes().iter().position(|b| *b == b',') {
            Some(i) => (&text[..i], Some(&text[i + 1..])),
            None => (text, None),
        };
        rest = after;
        Some(trim(cell))
    })
}

/// `text` without white space at either end, as `str::trim` gives it: ASCII
/// white space first, then Unicode white space only at a non-ASCII end.
fn trim(text: &str) -> &str {
    let text = text.trim_ascii();
    let plain = |b: Option<&u8>| b.is_none_or(u8::is_ascii);
    if plain(text.as_bytes().first()) && plain(text.as_bytes().last()) {
        text
    } else {
        text.trim()
    }
}

/// A CSV file's text split into its header and rows.
pub struct Csv<'a> {
    path: &'a Path,
    /// The header row as written.
    pub header: &'a str,
    /// 1-based line of the header row.
    pub header_line: usize,
    /// The column names.
    pub cols: Vec<&'a str>,
    /// Each data row: its 1-based line and its text.
    pub rows: Vec<(usize, &'a str)>,
    /// The domain of each column's cells, by its canonical name.
    domains: Vec<Option<(Interval, bool)>>,
}

impl<'a> Csv<'a> {
    /// Splits `text` (read from `path`); a leading UTF-8 byte-order mark, as
    /// spreadsheets write, is not part of the first column's name.
    pub fn parse(path: &'a Path, text: &'a str) -> Result<Csv<'a>> {
        let text = without_bom(text);
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.starts_with('#') && !l.trim().is_empty())
            .map(|(n, l)| (n + 1, l));
        let Some((header_line, header)) = lines.next() else {
            return Err(UsageError(format!("{}: no header row", path.display())).into());
        };
        let cols: Vec<&str> = cells(header).collect();
        Ok(Csv {
            path,
            header,
            header_line,
            domains: cols.iter().map(|c| domain(canonical(c))).collect(),
            cols,
            rows: lines.collect(),
        })
    }

    /// The index of column `name`.
    pub fn col(&self, name: &str) -> Option<usize> {
        self.cols.iter().position(|c| *c == name)
    }

    /// The index of the first column named `canonical` or one of its [`SPELLINGS`].
    pub fn find(&self, canonical_name: &str) -> Option<usize> {
        self.cols.iter().position(|c| canonical(c) == canonical_name)
    }

    /// The indices of the geometry columns, or an error naming the header line.
    pub fn geometry(&self) -> Result<[usize; 4]> {
        match GEOMETRY.map(|c| self.find(c)) {
            [Some(a), Some(b), Some(c), Some(d)] => Ok([a, b, c, d]),
            _ => Err(UsageError(format!(
                "{}:{}: the header needs {} (or theta_i, phi_i, theta_o, phi_o; see README, Input formats)",
                self.path.display(),
                self.header_line,
                GEOMETRY.join(", ")
            ))
            .into()),
        }
    }

    /// The number in column `i` of the row at `line` split into `fields`, checked
    /// against the domain of the column's canonical name; errors name the file,
    /// line and column as the header spells it.
    pub fn number(&self, line: usize, fields: &[&str], i: usize) -> Result<f64> {
        let name = self.cols.get(i).copied().unwrap_or("");
        let cell = fields.get(i).copied().unwrap_or("");
        let bad = |what: String| UsageError(format!("{}:{line}: {name} is {what}", self.path.display()));
        // fast-float2: the same correctly rounded value as `str::parse`, in two
        // thirds of its time, which is most of a large file's reading.
        let x: f64 = fast_float2::parse(cell).map_err(|_| bad(format!("{cell:?}, not a number")))?;
        match self.domains.get(i).copied().flatten() {
            Some((_, true)) if x.is_nan() => Ok(x),
            Some((d, _)) if !d.contains(x) => Err(bad(format!("{cell}, not a number in {d}")).into()),
            _ => Ok(x),
        }
    }
}

/// Bytes a [`Stream`] reads at a time.
const READ_BLOCK: usize = 8 << 20;
/// Bytes of whole lines parsed as one piece, pieces side by side.
const PIECE: usize = 256 << 10;

/// A CSV file read as a stream: its head (comments and the header row) at
/// once, then its data rows a block at a time, parsed side by side and handed
/// on in file order. Memory stays a few blocks, whatever the file's size.
pub struct Stream {
    path: std::path::PathBuf,
    reader: std::io::BufReader<std::fs::File>,
    /// The file's lines up to and including the header row (without a byte-order mark).
    pub head: String,
    /// Lines read so far.
    lines: usize,
}

impl Stream {
    /// Opens `path` and reads its head; an unreadable file is the caller's
    /// mistake (exit 2), bytes that are not UTF-8 make it corrupt at their line.
    pub fn open(path: &Path) -> Result<Stream> {
        use std::io::BufRead;
        let io = |e: std::io::Error| UsageError(format!("{}: {e}", path.display()));
        let file = std::fs::File::open(path).map_err(io)?;
        let mut reader = std::io::BufReader::with_capacity(1 << 16, file);
        let mut head = String::new();
        let mut lines = 0;
        let mut line = Vec::new();
        loop {
            line.clear();
            if reader.read_until(b'\n', &mut line).map_err(io)? == 0 {
                break;
            }
            lines += 1;
            let text = std::str::from_utf8(&line).map_err(|_| not_utf8(path, lines))?;
            let text = if lines == 1 { without_bom(text) } else { text };
            head.push_str(text);
            let row = text.trim_end_matches(['\n', '\r']);
            if !row.starts_with('#') && !row.trim().is_empty() {
                break;
            }
        }
        // Read ahead, so the rows' length can be estimated.
        reader.fill_buf().map_err(io)?;
        Ok(Stream {
            path: path.to_path_buf(),
            reader,
            head,
            lines,
        })
    }

    /// About how many lines are left, from the file's size and the lines read ahead
    /// (so a reader can reserve its memory once rather than grow it by doubling).
    pub fn estimated_lines(&self) -> usize {
        let ahead = self.reader.buffer();
        let lines = ahead.iter().filter(|b| **b == b'\n').count();
        let size = self.reader.get_ref().metadata().map_or(0, |m| m.len()) as usize;
        if lines == 0 {
            return 0;
        }
        let per_line = ahead.len() as f64 / lines as f64;
        (size.saturating_sub(self.head.len()) as f64 / per_line) as usize
    }

    /// Each data row (comments and blank lines skipped) through `parse` (its
    /// 1-based line and text), side by side, and the results to `sink` in file
    /// order. The first error in file order stops the stream.
    pub fn rows<T: Send>(
        mut self,
        parse: impl Fn(usize, &str) -> Result<T> + Sync,
        mut sink: impl FnMut(T),
    ) -> Result<()> {
        use rayon::prelude::*;
        use std::io::Read;
        let mut buf: Vec<u8> = Vec::with_capacity(READ_BLOCK + PIECE);
        let mut eof = false;
        while !eof || !buf.is_empty() {
            if !eof {
                let before = buf.len();
                let mut chunk = (&mut self.reader).take(READ_BLOCK as u64);
                let got = chunk
                    .read_to_end(&mut buf)
                    .map_err(|e| UsageError(format!("{}: {e}", self.path.display())))?;
                eof = got == 0 && buf.len() == before;
            }
            // Whole lines only; the rest waits for the next block.
            let cut = if eof {
                buf.len()
            } else {
                match buf.iter().rposition(|b| *b == b'\n') {
                    Some(i) => i + 1,
                    None => continue,
                }
            };
            let pieces = split_lines(&buf[..cut], self.lines);
            self.lines = pieces.last().map_or(self.lines, |(first, _, count)| first - 1 + count);
            let path = &self.path;
            let parsed: Vec<Result<Vec<T>>> = pieces
                .par_iter()
                .map(|(first, bytes, count)| {
                    let mut out = Vec::with_capacity(count + 1);
                    let mut each = |n: usize, line: &str| -> Result<()> {
                        let line = line.strip_suffix('\r').unwrap_or(line);
                        if !line.starts_with('#') && !trim(line).is_empty() {
                            out.push(parse(n, line)?);
                        }
                        Ok(())
                    };
                    // One check of the whole piece; a piece that fails it is
                    // checked line by line, for the error to name the line.
                    match std::str::from_utf8(bytes) {
                        Ok(text) => {
                            for (k, line) in text.split('\n').enumerate() {
                                each(first + k, line)?;
                            }
                        }
                        Err(_) => {
                            for (k, line) in bytes.split(|b| *b == b'\n').enumerate() {
                                let line = std::str::from_utf8(line).map_err(|_| not_utf8(path, first + k))?;
                                each(first + k, line)?;
                            }
                        }
                    }
                    Ok(out)
                })
                .collect();
            for piece in parsed {
                piece?.into_iter().for_each(&mut sink);
            }
            buf.drain(..cut);
        }
        Ok(())
    }
}

/// `bytes` (whole lines, the first of which is line `before + 1`) in pieces of
/// about [`PIECE`] bytes ending at a newline, each with its first line's
/// number, without its final newline, and with the newlines it held. The
/// newlines are counted side by side: counted in turn, they took longer than
/// the parse of the pieces on two cores.
fn split_lines(bytes: &[u8], before: usize) -> Vec<(usize, &[u8], usize)> {
    use rayon::prelude::*;
    let mut ends = Vec::new();
    let mut start = 0;
    while start < bytes.len() {
        let end = (start + PIECE).min(bytes.len());
        let end = match bytes[end - 1..].iter().position(|b| *b == b'\n') {
            Some(i) => end - 1 + i + 1,
            None => bytes.len(),
        };
        ends.push((start, end));
        start = end;
    }
    let counts: Vec<usize> = ends
        .par_iter()
        .map(|&(a, b)| bytes[a..b].iter().filter(|b| **b == b'\n').count())
        .collect();
    let mut line = before + 1;
    ends.iter()
        .zip(counts)
        .map(|(&(a, b), count)| {
            let piece = &bytes[a..b];
            let first = line;
            line += count;
            (first, piece.strip_suffix(b"\n").unwrap_or(piece), count)
        })
        .collect()
}

/// The error of a line that is not UTF-8.
fn not_utf8(path: &Path, line: usize) -> anyhow::Error {
    crate::session::SessionError::Corrupt {
        path: path.to_path_buf(),
        line,
        reason: "not UTF-8 text".into(),
    }
    .into()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_byte_order_mark_does_not_hide_the_first_column() {
        let text = "\u{feff}theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,Y\n30,0,10,180,60\n";
        let csv = Csv::parse(Path::new("a.csv"), text).unwrap();
        assert_eq!(csv.geometry().unwrap(), [0, 1, 2, 3]);
        assert_eq!(csv.rows, [(2, "30,0,10,180,60")]);
    }

    #[test]
    fn cells_read_as_str_split_and_trim_read_them_and_numbers_as_str_parse_does() {
        for row in ["", "1", " 1 ,2,, 3\t", "\u{a0}4\u{a0}, é ,x\u{2003}", ",", "a,\u{3000}"] {
            let want: Vec<&str> = row.split(',').map(str::trim).collect();
            assert_eq!(cells(row).collect::<Vec<_>>(), want, "{row:?}");
        }
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
        let mut texts: Vec<String> = (0..100_000)
            .map(|_| {
                let x: f64 = rand::Rng::random_range(&mut rng, -1e3..1e3);
                let e: i32 = rand::Rng::random_range(&mut rng, -30..30);
                [
                    x.to_string(),
                    format!("{x:.4}"),
                    format!("{x:e}"),
                    format!("{}e{e}", x.trunc()),
                ][rand::Rng::random_range(&mut rng, 0..4)]
                .clone()
            })
            .collect();
        for t in [
            "nan",
            "NaN",
            "-nan",
            "inf",
            "-inf",
            "+inf",
            "infinity",
            "Infinity",
            "+3",
            "-0",
            "0.0",
            ".5",
            "5.",
            "1e",
            "e5",
            "1e+5",
            "1E-5",
            "",
            " ",
            "-",
            ".",
            "1,0",
            "0x10",
            "1_000",
            "1.2.3",
            "١",
            "1e400",
            "4.9e-324",
            "2.2250738585072011e-308",
            "179769313486231570000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000",
        ] {
            texts.push(t.to_string());
        }
        let csv = Csv::parse(Path::new("n.csv"), "value\n").unwrap();
        for t in &texts {
            let got = csv.number(2, &[t.as_str()], 0).ok();
            let want = t.parse::<f64>().ok();
            assert_eq!(got.map(f64::to_bits), want.map(f64::to_bits), "{t:?}");
        }
    }

    #[test]
    fn a_stream_hands_on_every_row_in_order_with_its_line_across_pieces() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("big.csv");
        // Longer than a piece, with comments, blank lines, CRLF and no final newline.
        let mut text = String::from("\u{feff}# a comment\n\ntheta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,Y\r\n");
        let rows = 3 * PIECE / 20;
        for i in 0..rows {
            text.push_str(&format!("{},0,{},180,{i}\r\n", i % 80, (i * 7) % 80));
            if i % 1000 == 0 {
                text.push_str("# between\n\n");
            }
        }
        text.push_str("30,0,10,180,-1");
        std::fs::write(&path, &text).unwrap();
        let stream = Stream::open(&path).unwrap();
        assert!(stream.head.starts_with("# a comment") && stream.head.trim_end().ends_with(",Y"));
        let mut got = Vec::new();
        stream
            .rows(
                |n, line| Ok((n, line.split(',').nth(4).unwrap().to_string())),
                |r| got.push(r),
            )
            .unwrap();
        assert_eq!(got.len(), rows + 1);
        let want_lines: Vec<usize> = text
            .lines()
            .enumerate()
            .filter(|(n, l)| *n >= 3 && !l.starts_with('#') && !l.trim().is_empty())
            .map(|(n, _)| n + 1)
            .collect();
        assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), want_lines);
        assert!(got.iter().take(rows).enumerate().all(|(i, g)| g.1 == i.to_string()));
        assert_eq!(got[rows].1, "-1");
        // The first error in file order is the one reported, with its line.
        let bad = want_lines[rows / 2];
        let e = Stream::open(&path)
            .unwrap()
            .rows(
                |n, _| {
                    if n >= bad {
                        Err(anyhow::anyhow!("line {n}"))
                    } else {
                        Ok(())
                    }
                },
                |_| {},
            )
            .unwrap_err();
        assert_eq!(e.to_string(), format!("line {bad}"));
        // Bytes that are not UTF-8 make the file corrupt at their line.
        let mut bytes = text.into_bytes();
        let at = bytes.len() - 3;
        bytes[at] = 0xff;
        std::fs::write(&path, &bytes).unwrap();
        let e = Stream::open(&path)
            .unwrap()
            .rows(|_, _| Ok(()), |_: ()| {})
            .unwrap_err();
        assert!(e.to_string().contains(&format!(":{}", want_lines[rows])), "{e}");
    }

    #[test]
    fn angles_out_of_their_domain_are_refused_naming_file_line_and_column() {
        let text = "# c\ntheta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,brdf_Y_sr\n";
        let csv = Csv::parse(Path::new("a.csv"), text).unwrap();
        for (cell, col) in [("NaN", 0), ("inf", 1), ("-inf", 2), ("1e300", 3), ("-5", 0), ("95", 2)] {
            let mut f = vec!["30", "0", "10", "180", "0.1"];
            f[col] = cell;
            let e = csv.number(7, &f, col).unwrap_err().to_string();
            assert!(
                e.starts_with(&format!("a.csv:7: {} is {cell}, not a number in ", GEOMETRY[col])),
                "{e}"
            );
        }
        let f = ["30", "0", "10", "180", "NaN"];
        assert!(csv.number(7, &f, 4).unwrap().is_nan());
        let f = ["30", "0", "10", "180", "inf"];
        assert!(csv.number(7, &f, 4).is_err());
    }
}
