//! Praat TextGrid files: BEAT's word and phone alignments (`.TextGrid`, made by the Montreal
//! Forced Aligner), the synthetic corpus's, and the phone tiers of `scripts/align_phones.py`.
//!
//! Reading follows Praat's own text-file grammar: a file is a sequence of values (numbers,
//! `"strings"` with `""` for a quote, `<exists>`/`<absent>` flags); everything else is a
//! label for the reader (`xmin =`, `intervals [3]:`, `item []:`), and `!` starts a comment to
//! the end of the line. So the long form Praat writes by default and the short form
//! (values only) read the same way. UTF-8 (with or without a BOM) and UTF-16 with a BOM (what
//! Praat writes for non-ASCII text) are accepted. Interval and point tiers are kept; every
//! count is checked against what the file still holds before anything is allocated, every
//! time must be finite and the intervals of a tier in order.
//!
//! Written by hand: the crates.io TextGrid readers read the long form only.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Why a TextGrid file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TextGridError {
    #[error(transparent)]
    Io(#[from] unigesture_io::IoError),
    #[error("{}: not a Praat TextGrid: {message}", path.display())]
    Format { path: PathBuf, message: String },
    #[error("{}: no phone tier (tiers: {}); expected an interval tier named \"phones\" (BEAT, MFA) or \"phone\"", path.display(), if tiers.is_empty() { "none".to_string() } else { tiers.join(", ") })]
    NoPhoneTier { path: PathBuf, tiers: Vec<String> },
}

/// One labelled stretch of time; an empty `text` is a pause (BEAT, MFA) or unlabelled.
#[derive(Debug, Clone, PartialEq)]
pub struct Interval {
    pub xmin: f64,
    pub xmax: f64,
    pub text: String,
}

/// A point of a point tier (Praat's `TextTier`).
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    pub time: f64,
    pub mark: String,
}

#[derive(Debug, Clone, PartialEq)]
pub enum TierItems {
    Intervals(Vec<Interval>),
    Points(Vec<Point>),
}

#[derive(Debug, Clone, PartialEq)]
pub struct Tier {
    pub name: String,
    pub xmin: f64,
    pub xmax: f64,
    pub items: TierItems,
}

impl Tier {
    /// An interval tier.
    pub fn intervals(name: &str, xmin: f64, xmax: f64, intervals: Vec<Interval>) -> Self {
        Self { name: name.to_string(), xmin, xmax, items: TierItems::Intervals(intervals) }
    }

    /// The intervals of an interval tier (`None` for a point tier).
    pub fn as_intervals(&self) -> Option<&[Interval]> {
        match &self.items {
            TierItems::Intervals(v) => Some(v),
            TierItems::Points(_) => None,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct TextGrid {
    pub xmin: f64,
    pub xmax: f64,
    pub tiers: Vec<Tier>,
}

impl TextGrid {
    /// The first tier named `name` (case-insensitive).
    pub fn tier(&self, name: &str) -> Option<&Tier> {
        self.tiers.iter().find(|t| t.name.eq_ignore_ascii_case(name))
    }

    /// The phone intervals: the interval tier named `phones` or `phone` (BEAT's and MFA's
    /// name, case-insensitive).
    pub fn phones(&self, path: &Path) -> Result<&[Interval], TextGridError> {
        ["phones", "phone"].iter().filter_map(|n| self.tier(n).and_then(Tier::as_intervals)).next().ok_or_else(|| {
            TextGridError::NoPhoneTier { path: path.to_path_buf(), tiers: self.tiers.iter().map(|t| t.name.clone()).collect() }
        })
    }

    /// Praat's long text form (what Praat writes by default, and BEAT ships).
    pub fn to_long_string(&self) -> String {
        let mut s = String::new();
        let _ = write!(
            s,
            "File type = \"ooTextFile\"\nObject class = \"TextGrid\"\n\nxmin = {} \nxmax = {} \ntiers? <exists> \nsize = {} \nitem []: \n",
            self.xmin,
            self.xmax,
            self.tiers.len()
        );
        for (ti, tier) in self.tiers.iter().enumerate() {
            let class = match tier.items {
                TierItems::Intervals(_) => "IntervalTier",
                TierItems::Points(_) => "TextTier",
            };
            let _ = write!(
                s,
                "    item [{}]:\n        class = \"{class}\" \n        name = \"{}\" \n        xmin = {} \n        xmax = {} \n",
                ti + 1,
                quote(&tier.name),
                tier.xmin,
                tier.xmax
            );
            match &tier.items {
                TierItems::Intervals(iv) => {
                    let _ = writeln!(s, "        intervals: size = {} ", iv.len());
                    for (k, i) in iv.iter().enumerate() {
                        let _ = write!(
                            s,
                            "        intervals [{}]:\n            xmin = {} \n            xmax = {} \n            text = \"{}\" \n",
                            k + 1,
                            i.xmin,
                            i.xmax,
                            quote(&i.text)
                        );
                    }
                }
                TierItems::Points(pts) => {
                    let _ = writeln!(s, "        points: size = {} ", pts.len());
                    for (k, p) in pts.iter().enumerate() {
                        let _ = write!(
                            s,
                            "        points [{}]:\n            number = {} \n            mark = \"{}\" \n",
                            k + 1,
                            p.time,
                            quote(&p.mark)
                        );
                    }
                }
            }
        }
        s
    }
}

fn quote(s: &str) -> String {
    s.replace('"', "\"\"")
}

/// Reads a TextGrid file (module doc).
pub fn read_textgrid(path: impl AsRef<Path>) -> Result<TextGrid, TextGridError> {
    let path = path.as_ref();
    let bytes = unigesture_io::read(path)?;
    parse_textgrid(&bytes, path)
}

/// Parses TextGrid bytes; `path` names the source in errors.
pub fn parse_textgrid(bytes: &[u8], path: &Path) -> Result<TextGrid, TextGridError> {
    let fail = |message: String| TextGridError::Format { path: path.to_path_buf(), message };
    let text = decode_text(bytes).map_err(fail)?;
    let tokens = tokenize(&text).map_err(fail)?;
    Reader { tokens: &tokens, pos: 0 }.textgrid().map_err(fail)
}

fn decode_text(bytes: &[u8]) -> Result<String, String> {
    let utf16 = |be: bool| -> Result<String, String> {
        let body = &bytes[2..];
        if !body.len().is_multiple_of(2) {
            return Err("UTF-16 text of an odd number of bytes".into());
        }
        let units = body.chunks_exact(2).map(|c| if be { u16::from_be_bytes([c[0], c[1]]) } else { u16::from_le_bytes([c[0], c[1]]) });
        char::decode_utf16(units).collect::<Result<String, _>>().map_err(|e| format!("invalid UTF-16: {e}"))
    };
    match bytes {
        [0xFF, 0xFE, ..] => utf16(false),
        [0xFE, 0xFF, ..] => utf16(true),
        [0xEF, 0xBB, 0xBF, rest @ ..] => std::str::from_utf8(rest).map(str::to_string).map_err(|e| format!("invalid UTF-8: {e}")),
        _ => std::str::from_utf8(bytes).map(str::to_string).map_err(|e| format!("invalid UTF-8: {e}")),
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Token {
    Num(f64),
    Str(String),
    Flag(bool),
}

impl Token {
    fn what(&self) -> String {
        match self {
            Token::Num(x) => format!("the number {x}"),
            Token::Str(s) => format!("the text {s:?}"),
            Token::Flag(b) => (if *b { "<exists>" } else { "<absent>" }).to_string(),
        }
    }
}

/// Values in file order (module doc): numbers standing as words of their own outside `[...]`,
/// quoted strings, flags; labels and comments skipped.
fn tokenize(text: &str) -> Result<Vec<Token>, String> {
    let mut out = Vec::new();
    let mut chars = text.char_indices().peekable();
    let mut line = 1usize;
    while let Some((i, c)) = chars.next() {
        match c {
            '\n' => line += 1,
            '!' => {
                while let Some(&(_, c)) = chars.peek() {
                    if c == '\n' {
                        break;
                    }
                    chars.next();
                }
            }
            '"' => {
                let mut s = String::new();
                loop {
                    match chars.next() {
                        None => return Err(format!("a string opened on line {line} is never closed")),
                        Some((_, '"')) => {
                            if chars.peek().map(|&(_, c)| c) == Some('"') {
                                chars.next();
                                s.push('"');
                            } else {
                                break;
                            }
                        }
                        Some((_, c)) => {
                            if c == '\n' {
                                line += 1;
                            }
                            s.push(c);
                        }
                    }
                }
                out.push(Token::Str(s));
            }
            '[' => {
                for (_, c) in chars.by_ref() {
                    if c == ']' {
                        break;
                    }
                    if c == '\n' {
                        line += 1;
                    }
                }
            }
            '<' => {
                let mut w = String::new();
                for (_, c) in chars.by_ref() {
                    if c == '>' {
                        break;
                    }
                    w.push(c);
                }
                match w.as_str() {
                    "exists" => out.push(Token::Flag(true)),
                    "absent" => out.push(Token::Flag(false)),
                    _ => return Err(format!("unknown flag <{w}> on line {line}")),
                }
            }
            c if c.is_whitespace() => {}
            _ => {
                let mut end = i + c.len_utf8();
                while let Some(&(j, c)) = chars.peek() {
                    if c.is_whitespace() || c == '"' || c == '[' || c == '!' {
                        break;
                    }
                    end = j + c.len_utf8();
                    chars.next();
                }
                let word = &text[i..end];
                // `nan` and `inf` parse too: refused as values by the reader, never skipped
                if let Ok(x) = word.parse::<f64>() {
                    out.push(Token::Num(x));
                } else if word.starts_with(|c: char| c.is_ascii_digit() || c == '-' || c == '+' || c == '.')
                    && !word.ends_with(':')
                    && !word.ends_with('=')
                {
                    return Err(format!("{word:?} on line {line} is not a number"));
                }
            }
        }
    }
    Ok(out)
}

struct Reader<'t> {
    tokens: &'t [Token],
    pos: usize,
}

impl Reader<'_> {
    fn next(&mut self, want: &str) -> Result<&Token, String> {
        let t = self.tokens.get(self.pos).ok_or_else(|| format!("the file ends where {want} should be"))?;
        self.pos += 1;
        Ok(t)
    }

    fn string(&mut self, want: &str) -> Result<String, String> {
        match self.next(want)? {
            Token::Str(s) => Ok(s.clone()),
            t => Err(format!("{} where {want} (a quoted text) should be", t.what())),
        }
    }

    fn number(&mut self, want: &str) -> Result<f64, String> {
        match self.next(want)? {
            Token::Num(x) if x.is_finite() => Ok(*x),
            Token::Num(x) => Err(format!("{want} is {x}")),
            t => Err(format!("{} where {want} (a number) should be", t.what())),
        }
    }

    /// A count of items each made of `per_item` values, checked against what is left.
    fn count(&mut self, want: &str, per_item: usize) -> Result<usize, String> {
        let x = self.number(want)?;
        let left = (self.tokens.len() - self.pos) / per_item;
        if x < 0.0 || x.fract() != 0.0 || x > left as f64 {
            return Err(format!("{want} is {x}, but the file holds at most {left}"));
        }
        Ok(x as usize)
    }

    fn range(&mut self, what: &str) -> Result<(f64, f64), String> {
        let a = self.number(&format!("{what}'s xmin"))?;
        let b = self.number(&format!("{what}'s xmax"))?;
        if b < a {
            return Err(format!("{what} ends at {b} before it starts at {a}"));
        }
        Ok((a, b))
    }

    fn textgrid(&mut self) -> Result<TextGrid, String> {
        let file_type = self.string("the file type")?;
        if file_type != "ooTextFile" {
            return Err(format!("file type {file_type:?} (Praat's text files say \"ooTextFile\"; binary TextGrids are not read)"));
        }
        let class = self.string("the object class")?;
        if class != "TextGrid" {
            return Err(format!("object class {class:?}, not \"TextGrid\""));
        }
        let (xmin, xmax) = self.range("the grid")?;
        let n = match self.next("the tiers flag")? {
            Token::Flag(false) => 0,
            Token::Flag(true) => self.count("the number of tiers", 4)?,
            t => return Err(format!("{} where <exists> or <absent> should be", t.what())),
        };
        let mut tiers = Vec::with_capacity(n);
        for k in 0..n {
            let class = self.string(&format!("tier {}'s class", k + 1))?;
            let name = self.string(&format!("tier {}'s name", k + 1))?;
            let what = format!("tier {:?}", name);
            let (txmin, txmax) = self.range(&what)?;
            let items = match class.as_str() {
                "IntervalTier" => {
                    let m = self.count(&format!("{what}'s number of intervals"), 3)?;
                    let mut iv: Vec<Interval> = Vec::with_capacity(m);
                    for j in 0..m {
                        let (a, b) = self.range(&format!("{what}'s interval {}", j + 1))?;
                        let text = self.string(&format!("{what}'s interval {} text", j + 1))?;
                        if let Some(prev) = iv.last() {
                            if a < prev.xmax - 1e-9 {
                                return Err(format!(
                                    "{what}: interval {} starts at {a} before interval {} ends at {}",
                                    j + 1,
                                    j,
                                    prev.xmax
                                ));
                            }
                        }
                        iv.push(Interval { xmin: a, xmax: b, text });
                    }
                    TierItems::Intervals(iv)
                }
                "TextTier" => {
                    let m = self.count(&format!("{what}'s number of points"), 2)?;
                    let mut pts: Vec<Point> = Vec::with_capacity(m);
                    for j in 0..m {
                        let time = self.number(&format!("{what}'s point {} time", j + 1))?;
                        let mark = self.string(&format!("{what}'s point {} mark", j + 1))?;
                        pts.push(Point { time, mark });
                    }
                    TierItems::Points(pts)
                }
                other => return Err(format!("tier {} has class {other:?} (IntervalTier or TextTier)", k + 1)),
            };
            tiers.push(Tier { name, xmin: txmin, xmax: txmax, items });
        }
        Ok(TextGrid { xmin, xmax, tiers })
    }
}

/// ARPAbet's vowels (CMUdict's, stress digits dropped): the syllable nuclei of a phone tier.
pub const ARPABET_VOWELS: [&str; 15] = ["AA", "AE", "AH", "AO", "AW", "AY", "EH", "ER", "EY", "IH", "IY", "OW", "OY", "UH", "UW"];

/// A phone tier's label as read: trimmed, upper case, stress digits dropped; `None` for a pause
/// (empty, or `sil`, `sp`, `spn`, and pocketsphinx's `<sil>`, `+NSN+`, `+SPN+`).
pub fn phone_label(text: &str) -> Option<String> {
    let t = text.trim().trim_end_matches(|c: char| c.is_ascii_digit()).to_ascii_uppercase();
    match t.as_str() {
        "" | "SIL" | "SP" | "SPN" | "<SIL>" | "+NSN+" | "+SPN+" => None,
        _ => Some(t),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHORT: &str = "File type = \"ooTextFile\"\nObject class = \"TextGrid\"\n\n0\n1.5\n<exists>\n1\n\"IntervalTier\"\n\"phones\"\n0\n1.5\n3\n0\n0.2\n\"\"\n0.2\n0.9\n\"M\"\n0.9\n1.5\n\"AA1\"\n";

    fn parse(s: &str) -> Result<TextGrid, TextGridError> {
        parse_textgrid(s.as_bytes(), Path::new("x.TextGrid"))
    }

    #[test]
    fn short_and_long_forms_read_the_same() {
        let short = parse(SHORT).unwrap();
        let long = parse(&short.to_long_string()).unwrap();
        assert_eq!(short, long);
        let p = short.phones(Path::new("x")).unwrap();
        assert_eq!(p.len(), 3);
        assert_eq!(p[1], Interval { xmin: 0.2, xmax: 0.9, text: "M".into() });
    }

    #[test]
    fn long_form_with_points_quotes_comments_and_bom() {
        let mut g = parse(SHORT).unwrap();
        g.tiers.push(Tier {
            name: "notes \"a\"".into(),
            xmin: 0.0,
            xmax: 1.5,
            items: TierItems::Points(vec![Point { time: 0.5, mark: "say \"hi\"".into() }]),
        });
        let s = g.to_long_string().replace("xmin = 0 \nxmax = 1.5", "xmin = 0 ! start\nxmax = 1.5");
        let back = parse(&s).unwrap();
        assert_eq!(back, g);
        let mut bom = vec![0xEF, 0xBB, 0xBF];
        bom.extend_from_slice(s.as_bytes());
        assert_eq!(parse_textgrid(&bom, Path::new("x")).unwrap(), g);
        let utf16: Vec<u8> = [0xFF, 0xFE].into_iter().chain(s.encode_utf16().flat_map(u16::to_le_bytes)).collect();
        assert_eq!(parse_textgrid(&utf16, Path::new("x")).unwrap(), g);
    }

    #[test]
    fn bad_files_name_the_problem() {
        let err = |s: &str| parse(s).unwrap_err().to_string();
        assert!(err("").contains("file type"), "{}", err(""));
        assert!(err(&SHORT.replace("TextGrid\"", "Sound\"")).contains("object class"));
        // a huge count is refused before anything is allocated
        assert!(err(&SHORT.replace("1.5\n3\n", "1.5\n3000000000\n")).contains("holds at most"));
        assert!(err(&SHORT.replace("0.2\n0.9", "0.2\n0.1")).contains("ends at 0.1 before"));
        assert!(err(&SHORT.replace("0.9\n1.5\n\"AA1\"", "0.5\n1.5\n\"AA1\"")).contains("starts at 0.5 before"));
        assert!(err(&SHORT.replace("\"AA1\"\n", "\"AA1\n")).contains("never closed"));
        assert!(err(&SHORT.replace("0.2\n0.9", "0.2\nnan")).contains("is NaN"));
        assert!(err(&SHORT.replace("0.2\n0.9", "0.2\n1e999")).contains("is inf"));
        let cut = SHORT.find("\n\n").unwrap();
        assert!(err(&SHORT[..cut]).contains("the file ends where the grid's xmin should be"), "{}", err(&SHORT[..cut]));
        assert!(err(&SHORT.replace("\n1\n\"IntervalTier\"", "\n2\n\"IntervalTier\"")).contains("ends where tier 2's class"));
        assert!(err(&SHORT[..SHORT.len() - 10]).contains("holds at most 2"));
        let e = parse_textgrid(&[0xFF, 0xFE, 0x41], Path::new("odd.TextGrid")).unwrap_err().to_string();
        assert!(e.starts_with("odd.TextGrid: ") && e.contains("odd number"), "{e}");
        let words_only = parse(&SHORT.replace("\"phones\"", "\"words\"")).unwrap();
        let e = words_only.phones(Path::new("w.TextGrid")).unwrap_err().to_string();
        assert!(e.contains("w.TextGrid") && e.contains("no phone tier") && e.contains("words"), "{e}");
    }

    #[test]
    fn labels_drop_stress_and_pauses() {
        assert_eq!(phone_label("AA1").as_deref(), Some("AA"));
        assert_eq!(phone_label("m"), Some("M".into()));
        for p in ["", " ", "sil", "SP", "spn", "<sil>", "+NSN+"] {
            assert_eq!(phone_label(p), None, "{p}");
        }
    }

    #[test]
    fn truncations_and_bit_flips_never_panic() {
        let long = parse(SHORT).unwrap().to_long_string().into_bytes();
        let mut rng = 0x9E37_79B9_7F4A_7C15u64;
        for n in 0..long.len() {
            let _ = parse_textgrid(&long[..n], Path::new("x"));
        }
        for _ in 0..2000 {
            let mut b = long.clone();
            for _ in 0..3 {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                let at = (rng % b.len() as u64) as usize;
                b[at] ^= 1 << ((rng >> 32) % 8);
            }
            let _ = parse_textgrid(&b, Path::new("x"));
        }
    }
}
