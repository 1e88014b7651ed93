//! Sealed binary files: `magic (8 bytes) | header length (u64 LE) | JSON header | payload |
//! BLAKE3 of everything before it`. A reader gets the header and payload of a complete file
//! written by the same kind of writer, or an error; never a torn or foreign file's contents.
//! Used by the dataset cache and the training checkpoints.

/// Seals `header` (JSON) and `payload` under `magic`.
pub fn seal(magic: &[u8; 8], header: &[u8], payload: &[u8]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(8 + 8 + header.len() + payload.len() + 32);
    bytes.extend_from_slice(magic);
    bytes.extend_from_slice(&(header.len() as u64).to_le_bytes());
    bytes.extend_from_slice(header);
    bytes.extend_from_slice(payload);
    let hash = blake3::hash(&bytes);
    bytes.extend_from_slice(hash.as_bytes());
    bytes
}

/// What is wrong with a file that does not open as a sealed file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SealError {
    #[error("shorter than its checksum (truncated)")]
    Truncated,
    #[error("checksum mismatch (truncated or corrupted)")]
    Checksum,
    #[error("not a {0} file")]
    Foreign(String),
    #[error("header runs past the end")]
    HeaderPastEnd,
}

/// The (header, payload) of a sealed file; an error says what is wrong with it.
pub fn open<'a>(bytes: &'a [u8], magic: &[u8; 8]) -> Result<(&'a [u8], &'a [u8]), SealError> {
    let body_len = bytes.len().checked_sub(32).ok_or(SealError::Truncated)?;
    let (body, hash) = bytes.split_at(body_len);
    if blake3::hash(body).as_bytes() != hash {
        return Err(SealError::Checksum);
    }
    if body.len() < 16 || &body[..8] != magic {
        let kind = String::from_utf8_lossy(magic);
        return Err(SealError::Foreign(kind.trim_end_matches('\0').to_string()));
    }
    let header_len = u64::from_le_bytes(body[8..16].try_into().expect("8 bytes")) as usize;
    let header_end = 16usize
        .checked_add(header_len)
        .filter(|&end| end <= body.len())
        .ok_or(SealError::HeaderPastEnd)?;
    Ok((&body[16..header_end], &body[header_end..]))
}
