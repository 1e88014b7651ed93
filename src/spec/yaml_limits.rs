//! Reading grid and manifest YAML within the parser's safety limits, and saying those limits in
//! the user's terms.
//!
//! yaml_serde refuses collections nested more than 128 deep, but only after its scanner has read
//! the whole document into events, and that scanner is quadratic in flow-nesting depth (it
//! revisits one pending simple key per open `[` or `{` on every token). A 40 kB line of brackets
//! took 1–2 s to refuse and a 1 MiB one (the largest grid read) would take hours. So when a
//! cheap lexical pass sees flow collections open more than 128 deep, the parser first reads a
//! shortened copy: the text up to a little past that point, with the open collections closed.
//! If that copy is refused for its depth, so is the whole file, at the same place: the events
//! before the cut are the same, and a cut can only lower the depth. So is a refusal of something
//! before the excess (a typed field given a sequence): the parser reads events in order. Anything
//! else, a lexical pass that was wrong included, falls back to parsing the whole text. (One
//! difference remains: a syntax error after the cut, which the whole text would report first.)

use serde::de::DeserializeOwned;

/// yaml_serde's recursion limit: containers nested deeper are refused.
pub const PARSER_DEPTH_LIMIT: usize = 128;

/// How far past the excess the shortened copy reaches. libyaml gives up a simple key (an
/// implicit `key:` whose colon is still ahead) 1024 characters after it starts, so by then
/// every token before the excess is what it is in the whole text.
pub const SIMPLE_KEY_REACH: usize = 1024;

/// A YAML error with the key path where it happened.
pub type TrackedError = serde_path_to_error::Error<serde_yaml::Error>;

/// Deserialises `source` as serde_path_to_error over yaml_serde would, but refuses deep flow
/// nesting in time linear in the text (see the module doc).
pub fn deserialize<T: DeserializeOwned>(source: &str) -> Result<T, TrackedError> {
    if let Some(excess) = shortened_past_excess_nesting(source)
        && let Err(refusal) = deserialize_whole::<T>(&excess.shortened)
        && (is_depth_refusal(refusal.inner()) || is_before(refusal.inner(), &excess))
    {
        return Err(refusal);
    }
    deserialize_whole(source)
}

fn deserialize_whole<T: DeserializeOwned>(source: &str) -> Result<T, TrackedError> {
    serde_path_to_error::deserialize(serde_yaml::Deserializer::from_str(source))
}

fn is_depth_refusal(error: &serde_yaml::Error) -> bool {
    error.to_string().starts_with("recursion limit exceeded")
}

/// Whether the parser refused something it read before the excess (a sequence where a typed
/// field wants a number, say): the rest of the text cannot make that acceptable.
fn is_before(error: &serde_yaml::Error, excess: &ExcessNesting) -> bool {
    error
        .location()
        .is_some_and(|at| (at.line(), at.column()) < (excess.line, excess.column))
}

/// The parser's limit messages, said in the user's terms (`message` without its position;
/// `what` is the kind of file, as in "expected a grid of a few levels").
pub fn explain_limit(message: &str, what: &str) -> String {
    match message {
        "recursion limit exceeded" => format!(
            "nested more than {PARSER_DEPTH_LIMIT} levels deep (recursion limit exceeded); \
             expected a {what} of a few levels"
        ),
        "repetition limit exceeded" => {
            "aliases expand to too many values (repetition limit exceeded, \
             as in a \"billion laughs\" file); expected aliases that are used a few times"
                .into()
        }
        _ => message.to_string(),
    }
}

/// Where the lexical pass saw flow collections open more than [`PARSER_DEPTH_LIMIT`] deep, and
/// the shortened copy of the text that the parser reads first.
#[derive(Debug, Clone, PartialEq)]
pub struct ExcessNesting {
    /// 1-based line and column (in characters) of the bracket that opened one level too many.
    pub line: usize,
    pub column: usize,
    /// The text to [`SIMPLE_KEY_REACH`] bytes past that bracket, the collections still open
    /// there closed.
    pub shortened: String,
}

/// The lexical pass: brackets that open flow collections, outside quoted scalars, comments and
/// block scalars (`|`, `>`). In block context a bracket opens a collection only where a value
/// starts (after `: `, `- `, `? ` or an indentation); `a [b` there is plain text. `None` when
/// the nesting stays within the limit, or when the text ends before the cut (then the whole
/// text is short past the excess and cheap to scan).
pub fn shortened_past_excess_nesting(source: &str) -> Option<ExcessNesting> {
    let bytes = source.as_bytes();
    let mut closers: Vec<u8> = Vec::new(); // innermost last
    let mut excess: Option<(usize, usize, usize)> = None; // byte index, line, column
    let (mut line, mut line_start) = (1, 0);
    // The indentation of the current line, and the last non-blank byte before this one on it.
    let mut indent = 0;
    let mut last_token_byte: Option<u8> = None;
    let mut i = 0;
    while i < bytes.len() {
        let byte = bytes[i];
        if byte == b'\n' {
            line += 1;
            line_start = i + 1;
            indent = bytes[i + 1..].iter().take_while(|&&b| b == b' ').count();
            last_token_byte = None;
            i += 1;
            continue;
        }
        let after_blank = i == line_start || matches!(bytes[i - 1], b' ' | b'\t' | b'\r');
        let in_flow = !closers.is_empty();
        // Where a block-context token can start: at the line's first token or after an
        // indicator that a value follows.
        let value_start = after_blank && matches!(last_token_byte, None | Some(b':' | b'-' | b'?'));
        match byte {
            b'#' if after_blank => {
                i = end_of_line(bytes, i);
                continue;
            }
            b'"' | b'\'' if after_blank || matches!(last_token_byte, Some(b'[' | b'{' | b',')) => {
                i = end_of_quoted(bytes, i)? + 1;
                last_token_byte = Some(byte);
                continue;
            }
            b'|' | b'>' if !in_flow && value_start => {
                // A block scalar: its lines are those indented deeper than this one.
                i = end_of_line(bytes, i);
                while i < bytes.len() {
                    let next = i + 1;
                    let depth = bytes[next..].iter().take_while(|&&b| b == b' ').count();
                    let blank = matches!(bytes.get(next + depth), None | Some(b'\n'));
                    if !blank && depth <= indent {
                        break;
                    }
                    line += 1;
                    line_start = next;
                    i = end_of_line(bytes, next);
                }
                continue;
            }
            b'[' | b'{' if in_flow || value_start => {
                closers.push(if byte == b'[' { b']' } else { b'}' });
                if excess.is_none() && closers.len() > PARSER_DEPTH_LIMIT {
                    let column = source[line_start..i].chars().count() + 1;
                    excess = Some((i, line, column));
                }
            }
            b']' | b'}' if in_flow => match closers.pop() {
                Some(closer) if closer == byte => {}
                _ => return None, // unbalanced: the parser's own error says where
            },
            _ => {}
        }
        if !matches!(byte, b' ' | b'\t' | b'\r') {
            last_token_byte = Some(byte);
        }
        // Cut after an ASCII byte only, so the cut is a character boundary.
        if let Some((at, line, column)) = excess
            && i >= at + SIMPLE_KEY_REACH
            && byte.is_ascii()
        {
            let mut shortened = String::with_capacity(i + 3 + closers.len());
            shortened.push_str(&source[..=i]);
            // The blank keeps a closer from joining a plain scalar or a colon.
            shortened.push(' ');
            shortened.extend(closers.iter().rev().map(|&c| c as char));
            shortened.push('\n');
            return Some(ExcessNesting {
                line,
                column,
                shortened,
            });
        }
        i += 1;
    }
    None
}

/// The index of the line break that ends the line holding `from` (or the text's length).
fn end_of_line(bytes: &[u8], from: usize) -> usize {
    bytes[from..]
        .iter()
        .position(|&b| b == b'\n')
        .map_or(bytes.len(), |offset| from + offset)
}

/// The index of the quote that closes the quoted scalar opening at `open`. In a double-quoted
/// scalar a backslash escapes the next byte; in a single-quoted one `''` is a quote.
fn end_of_quoted(bytes: &[u8], open: usize) -> Option<usize> {
    let quote = bytes[open];
    let mut i = open + 1;
    while i < bytes.len() {
        match bytes[i] {
            b'\\' if quote == b'"' => i += 2,
            b'\'' if quote == b'\'' && bytes.get(i + 1) == Some(&b'\'') => i += 2,
            b if b == quote => return Some(i),
            _ => i += 1,
        }
    }
    None
}
