//! Reading grid and manifest YAML within the parser's safety limits, and saying those limits in
//! the user's terms.
//!
//! yaml_serde refuses collections nested more than 128 deep, but only after its scanner has read
//! the whole document into events, and that scanner is quadratic in flow-nesting depth (it
//! revisits one pending simple key per open `[` or `{` on every token). A 40 kB line of brackets
//! took 1–2 s to refuse and a 1 MiB one (the largest grid read) would take hours. So when a
//! cheap lexical pass sees flow collections open more than 128 deep, the parser first reads a
//! shortened copy: each such collection cut a little past that point and closed there, the text
//! after it kept. If that copy is refused for its depth, so is the whole file, at the same place:
//! the events before the first cut are the same, and a cut can only lower the depth. So is a
//! refusal of something before the first excess (a typed field given a sequence): the parser
//! reads events in order, and every field after the cuts is still there. Anything else, a
//! lexical pass that was wrong included, falls back to parsing the whole text. (Two differences
//! remain: a syntax error inside a cut part, which the whole text would report first; and, where
//! the lexical pass was fooled by a plain scalar holding brackets, that scalar is shortened in
//! the copy, which changes nothing for a string field.)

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
        && (is_depth_refusal(refusal.inner())
            || (excess.rest_kept && is_before(refusal.inner(), &excess)))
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

/// A parser's message as errors here print it: without serde_yaml's " at line X column Y"
/// suffix (errors print the position themselves), and with every quoted excerpt of the input
/// shortened ([`shorten_quoted`]).
pub fn error_text(message: &str) -> String {
    let stripped = match message.rfind(" at line ") {
        Some(i) => &message[..i],
        None => message,
    };
    shorten_quoted(stripped)
}

/// The longest quoted excerpt of a file's content an error message keeps (characters).
pub const QUOTED_EXCERPT_CHARS: usize = 40;

/// `message` with every double-quoted excerpt of the input (serde's `invalid type: string
/// "…"`, which serde writes escaped, as Rust's `{:?}` does) cut to [`QUOTED_EXCERPT_CHARS`]
/// characters, an escape sequence (`\"`, `\n`, `\u{7}`) counting as one and never cut, so
/// that an error about a file never echoes much of it (a grid pointed at a file of secrets).
/// Any control character left unescaped is escaped.
pub fn shorten_quoted(message: &str) -> String {
    let mut out = String::with_capacity(message.len().min(512));
    let mut chars = message.chars().peekable();
    let mut quoted = false;
    let mut kept = 0;
    while let Some(c) = chars.next() {
        let mut unit = String::new();
        unit.push(c);
        if quoted && c == '\\' {
            // One escape sequence: `\x`, or `\u{…}` up to its closing brace.
            if let Some(next) = chars.next() {
                unit.push(next);
                if next == 'u' && chars.peek() == Some(&'{') {
                    for d in chars.by_ref() {
                        unit.push(d);
                        if d == '}' {
                            break;
                        }
                    }
                }
            }
        } else if c == '"' {
            quoted = !quoted;
            kept = 0;
            out.push(c);
            continue;
        }
        if quoted {
            kept += 1;
            if kept > QUOTED_EXCERPT_CHARS {
                if kept == QUOTED_EXCERPT_CHARS + 1 {
                    out.push('…');
                }
                continue;
            }
        }
        for u in unit.chars() {
            if u.is_control() {
                out.extend(u.escape_default());
            } else {
                out.push(u);
            }
        }
    }
    out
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
    /// 1-based line and column (in characters) of the first bracket that opened one level too
    /// many.
    pub line: usize,
    pub column: usize,
    /// The text with every too-deep flow collection cut [`SIMPLE_KEY_REACH`] bytes past its
    /// excess and closed there, and the text after the collection kept.
    pub shortened: String,
    /// Whether the text after each cut collection is kept. Not when one never closes: then the
    /// copy ends at its cut, and only a refusal for depth may stand (a field after the cut
    /// would be missing from the copy).
    pub rest_kept: bool,
}

/// A flow collection open more than [`PARSER_DEPTH_LIMIT`] deep, outermost bracket first.
struct DeepRun {
    excess_at: usize,
    /// Where it is cut (inclusive) and the closers for what is open there, innermost first.
    cut: Option<(usize, String)>,
}

/// The lexical pass: brackets that open flow collections, outside quoted scalars, comments and
/// block scalars (`|`, `>`). In block context a bracket opens a collection only where a value
/// starts (after `: `, `- `, `? ` or an indentation); `a [b` there is plain text. `None` when
/// no collection goes [`SIMPLE_KEY_REACH`] bytes past the limit (the whole text is then cheap
/// to scan).
///
/// (Long: a single-pass lexer over the bytes; its cursors (line, indentation, open brackets, the
/// deep run and its cut) change together, and split into functions they would travel as seven
/// mutable arguments.)
pub fn shortened_past_excess_nesting(source: &str) -> Option<ExcessNesting> {
    let bytes = source.as_bytes();
    let mut closers: Vec<u8> = Vec::new(); // innermost last
    let mut first_excess: Option<(usize, usize)> = None; // line, column
    let mut run: Option<DeepRun> = None;
    // (cut, closers, where the text resumes): the parts left out of the copy.
    let mut cuts: Vec<(usize, String, usize)> = Vec::new();
    let mut rest_kept = true;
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
                match end_of_quoted(bytes, i) {
                    Some(end) => i = end + 1,
                    None => break, // unterminated: as the end of the text
                }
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
                if run.is_none() && closers.len() > PARSER_DEPTH_LIMIT {
                    let column = source[line_start..i].chars().count() + 1;
                    first_excess.get_or_insert((line, column));
                    run = Some(DeepRun {
                        excess_at: i,
                        cut: None,
                    });
                }
            }
            b']' | b'}' if in_flow => {
                if closers.pop() != Some(byte) {
                    // Unbalanced: the parser stops there with its own error, so nothing after it
                    // is scanned; before any deep collection the whole text is cheap.
                    run.as_ref()?;
                    break;
                }
                if closers.is_empty()
                    && let Some(DeepRun { cut, .. }) = run.take()
                    && let Some((at, closing)) = cut
                {
                    cuts.push((at, closing, i + 1));
                }
            }
            _ => {}
        }
        if !matches!(byte, b' ' | b'\t' | b'\r') {
            last_token_byte = Some(byte);
        }
        // Cut after an ASCII byte only, so the cut is a character boundary.
        if let Some(deep) = &mut run
            && deep.cut.is_none()
            && i >= deep.excess_at + SIMPLE_KEY_REACH
            && byte.is_ascii()
        {
            deep.cut = Some((i, closers.iter().rev().map(|&c| c as char).collect()));
        }
        i += 1;
    }
    // A collection still open at the end (or where the scan stopped) ends the copy at its cut.
    if let Some(DeepRun {
        cut: Some((at, closing)),
        ..
    }) = run
    {
        cuts.push((at, closing, bytes.len()));
        rest_kept = false;
    }
    let (line, column) = first_excess?;
    if cuts.is_empty() {
        return None;
    }
    let mut shortened = String::with_capacity(source.len().min(1 << 16));
    let mut from = 0;
    for (at, closing, resume) in cuts {
        shortened.push_str(&source[from..=at]);
        // The blank keeps a closer from joining a plain scalar or a colon.
        shortened.push(' ');
        shortened.push_str(&closing);
        from = resume;
    }
    if rest_kept {
        shortened.push_str(&source[from..]);
    } else {
        shortened.push('\n');
    }
    Some(ExcessNesting {
        line,
        column,
        shortened,
        rest_kept,
    })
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
