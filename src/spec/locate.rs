//! Finding where a key path sits in a YAML file, so that errors found after layering (when the
//! values have lost their positions) can still name the file's line and column.
//!
//! serde_yaml attaches the position of the node being read to any error raised while reading it.
//! [`locate`] walks the document along the path with a visitor and raises an error exactly at the
//! target node; that error's position is the answer. No second YAML parser is needed.

use serde::de::{self, DeserializeSeed, Deserializer, IgnoredAny, MapAccess, SeqAccess, Visitor};
use std::fmt;

/// The largest grid or manifest file read (a grid is a few kilobytes; this refuses a wrong path,
/// a device or a runaway generated file before reading it).
pub const MAX_SPEC_FILE_BYTES: u64 = 1 << 20;

/// Reads a grid or manifest file: a regular file of at most [`MAX_SPEC_FILE_BYTES`], in UTF-8
/// with line breaks an editor shows. `what` names it in errors ("grid file").
pub fn read_spec_file(file: &std::path::Path, what: &str) -> Result<String, super::SpecError> {
    use std::io::Read;
    let fail = |position, message: String| {
        super::SpecError::new(file, position, KeyPath::default(), message)
    };
    let meta = std::fs::metadata(file)
        .map_err(|e| fail(None, format!("failed to read the {what}: {e}")))?;
    if !meta.is_file() {
        return Err(fail(
            None,
            format!("failed to read the {what}: not a regular file"),
        ));
    }
    let mut bytes = Vec::new();
    std::fs::File::open(file)
        .and_then(|f| f.take(MAX_SPEC_FILE_BYTES + 1).read_to_end(&mut bytes))
        .map_err(|e| fail(None, format!("failed to read the {what}: {e}")))?;
    if bytes.len() as u64 > MAX_SPEC_FILE_BYTES {
        return Err(fail(
            None,
            format!(
                "the {what} is larger than {MAX_SPEC_FILE_BYTES} bytes; expected a grid of a few kilobytes"
            ),
        ));
    }
    let text = String::from_utf8(bytes).map_err(|_| {
        fail(
            None,
            format!("failed to read the {what}: stream did not contain valid UTF-8"),
        )
    })?;
    refuse_foreign_line_breaks(file, &text)?;
    Ok(text)
}

/// An error at the first line break [`foreign_line_break`] finds, if any.
pub fn refuse_foreign_line_breaks(
    file: &std::path::Path,
    text: &str,
) -> Result<(), super::SpecError> {
    match foreign_line_break(text) {
        None => Ok(()),
        Some((line, column, kind)) => Err(super::SpecError::new(
            file,
            Some((line, column)),
            KeyPath::default(),
            format!("{kind}; expected lines ending in \\n or \\r\\n"),
        )),
    }
}

/// The first line break YAML counts but editors do not (a lone `\r`, NEL, U+2028 or U+2029), as
/// a 1-based line and column in `\n` lines. YAML's error positions count those breaks, so a file
/// holding one would get positions that point at the wrong place; such files are refused instead.
pub fn foreign_line_break(source: &str) -> Option<(usize, usize, &'static str)> {
    let mut chars = source.chars().peekable();
    let (mut line, mut column) = (1, 1);
    while let Some(c) = chars.next() {
        let name = match c {
            '\n' => {
                (line, column) = (line + 1, 1);
                continue;
            }
            '\r' if chars.peek() == Some(&'\n') => None,
            '\r' => Some("a carriage return without a line feed (an old Mac line ending)"),
            '\u{85}' => Some("a NEL character (U+0085)"),
            '\u{2028}' => Some("a line separator (U+2028)"),
            '\u{2029}' => Some("a paragraph separator (U+2029)"),
            _ => None,
        };
        if let Some(name) = name {
            return Some((line, column, name));
        }
        column += 1;
    }
    None
}

/// One step of a key path: a mapping key or a sequence index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Segment {
    Key(String),
    Index(usize),
}

/// A key path such as `axes."model.name"[1]`, printed the way users write it.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct KeyPath(pub Vec<Segment>);

impl KeyPath {
    pub fn keys<'a>(keys: impl IntoIterator<Item = &'a str>) -> Self {
        KeyPath(
            keys.into_iter()
                .map(|k| Segment::Key(k.to_string()))
                .collect(),
        )
    }

    pub fn join(&self, other: &KeyPath) -> KeyPath {
        let mut segments = self.0.clone();
        segments.extend(other.0.iter().cloned());
        KeyPath(segments)
    }

    pub fn child(&self, segment: Segment) -> KeyPath {
        let mut segments = self.0.clone();
        segments.push(segment);
        KeyPath(segments)
    }

    /// Parses serde_path_to_error's rendering (`train.lr`, `seeds[2]`) back into segments.
    pub fn from_serde_path(path: &serde_path_to_error::Path) -> KeyPath {
        use serde_path_to_error::Segment as S;
        KeyPath(
            path.iter()
                .filter_map(|segment| match segment {
                    S::Seq { index } => Some(Segment::Index(*index)),
                    S::Map { key } => Some(Segment::Key(key.clone())),
                    S::Enum { variant } => Some(Segment::Key(variant.clone())),
                    S::Unknown => None,
                })
                .collect(),
        )
    }
}

impl fmt::Display for KeyPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.is_empty() {
            return write!(f, "(document)");
        }
        for (i, segment) in self.0.iter().enumerate() {
            match segment {
                Segment::Key(key) => {
                    let plain = !key.is_empty()
                        && key
                            .chars()
                            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
                    let dot = if i > 0 { "." } else { "" };
                    if plain {
                        write!(f, "{dot}{key}")?;
                    } else {
                        write!(f, "{dot}{key:?}")?;
                    }
                }
                Segment::Index(index) => write!(f, "[{index}]")?,
            }
        }
        Ok(())
    }
}

const FOUND: &str = "ctin-exp: located";

/// Line and column (1-based) of the node at `path` in `source`, or of its deepest existing
/// ancestor when the path does not exist (an unknown key reports where its parent is).
pub fn locate(source: &str, path: &KeyPath) -> Option<(usize, usize)> {
    for len in (0..=path.0.len()).rev() {
        let deserializer = serde_yaml::Deserializer::from_str(source);
        if let Err(error) = (Locate { path: &path.0[..len] }).deserialize(deserializer)
            // The message is prefixed with the node's path, so look for the marker anywhere.
            && error.to_string().contains(FOUND)
        {
            return error.location().map(|l| (l.line(), l.column()));
        }
    }
    None
}

struct Locate<'a> {
    path: &'a [Segment],
}

impl<'de> DeserializeSeed<'de> for Locate<'_> {
    type Value = ();

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<(), D::Error> {
        if self.path.is_empty() {
            // Reading the node's first event attaches its position to the error we raise.
            return deserializer.deserialize_any(Found);
        }
        deserializer.deserialize_any(Walk { path: self.path })
    }
}

/// Fails on whatever node it is asked to read: the position of that failure is the answer.
struct Found;

impl<'de> Visitor<'de> for Found {
    type Value = ();
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("any node")
    }
    fn visit_map<A: MapAccess<'de>>(self, _: A) -> Result<(), A::Error> {
        Err(de::Error::custom(FOUND))
    }
    fn visit_seq<A: SeqAccess<'de>>(self, _: A) -> Result<(), A::Error> {
        Err(de::Error::custom(FOUND))
    }
    fn visit_bool<E: de::Error>(self, _: bool) -> Result<(), E> {
        Err(E::custom(FOUND))
    }
    fn visit_i64<E: de::Error>(self, _: i64) -> Result<(), E> {
        Err(E::custom(FOUND))
    }
    fn visit_u64<E: de::Error>(self, _: u64) -> Result<(), E> {
        Err(E::custom(FOUND))
    }
    fn visit_f64<E: de::Error>(self, _: f64) -> Result<(), E> {
        Err(E::custom(FOUND))
    }
    fn visit_str<E: de::Error>(self, _: &str) -> Result<(), E> {
        Err(E::custom(FOUND))
    }
    fn visit_unit<E: de::Error>(self) -> Result<(), E> {
        Err(E::custom(FOUND))
    }
    fn visit_none<E: de::Error>(self) -> Result<(), E> {
        Err(E::custom(FOUND))
    }
    fn visit_some<D: Deserializer<'de>>(self, _: D) -> Result<(), D::Error> {
        Err(de::Error::custom(FOUND))
    }
    fn visit_enum<A: de::EnumAccess<'de>>(self, _: A) -> Result<(), A::Error> {
        Err(de::Error::custom(FOUND))
    }
}

/// Descends one segment of the path and skips everything else.
struct Walk<'a> {
    path: &'a [Segment],
}

impl<'de> Visitor<'de> for Walk<'_> {
    type Value = ();
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a mapping or sequence")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        let Segment::Key(wanted) = &self.path[0] else {
            return Ok(());
        };
        while let Some(key) = map.next_key::<serde_yaml::Value>()? {
            if key_text(&key).as_deref() == Some(wanted.as_str()) {
                return map.next_value_seed(Locate {
                    path: &self.path[1..],
                });
            }
            map.next_value::<IgnoredAny>()?;
        }
        Ok(())
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        let Segment::Index(wanted) = self.path[0] else {
            return Ok(());
        };
        let mut index = 0;
        while index < wanted {
            if seq.next_element::<IgnoredAny>()?.is_none() {
                return Ok(());
            }
            index += 1;
        }
        seq.next_element_seed(Locate {
            path: &self.path[1..],
        })
        .map(|_| ())
    }

    // Scalars have no children: the path does not exist below them.
    fn visit_bool<E: de::Error>(self, _: bool) -> Result<(), E> {
        Ok(())
    }
    fn visit_i64<E: de::Error>(self, _: i64) -> Result<(), E> {
        Ok(())
    }
    fn visit_u64<E: de::Error>(self, _: u64) -> Result<(), E> {
        Ok(())
    }
    fn visit_f64<E: de::Error>(self, _: f64) -> Result<(), E> {
        Ok(())
    }
    fn visit_str<E: de::Error>(self, _: &str) -> Result<(), E> {
        Ok(())
    }
    fn visit_unit<E: de::Error>(self) -> Result<(), E> {
        Ok(())
    }
    fn visit_none<E: de::Error>(self) -> Result<(), E> {
        Ok(())
    }
}

/// The text of a scalar mapping key (YAML keys may be numbers or booleans too).
pub fn key_text(key: &serde_yaml::Value) -> Option<String> {
    match key {
        serde_yaml::Value::String(s) => Some(s.clone()),
        serde_yaml::Value::Number(n) => Some(n.to_string()),
        serde_yaml::Value::Bool(b) => Some(b.to_string()),
        _ => None,
    }
}
