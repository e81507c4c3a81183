//! Packets off a byte stream: one packet split off a buffer, and a framer that accumulates
//! reads.
use super::*;

/// Splits a packet off the front of `buf`: its type byte and payload, and the bytes used.
/// [`DecodeError::Incomplete`] means more bytes are needed; [`DecodeError::BadSize`] that
/// the stream is not RTDE (nothing after it can be framed).
pub fn split_packet(buf: &[u8]) -> Result<(u8, &[u8], usize), DecodeError> {
    if buf.len() < HEADER_LEN {
        return Err(DecodeError::Incomplete { needed: HEADER_LEN });
    }
    let size = u16::from_be_bytes([buf[0], buf[1]]);
    if (size as usize) < HEADER_LEN {
        return Err(DecodeError::BadSize(size));
    }
    let size = size as usize;
    if buf.len() < size {
        return Err(DecodeError::Incomplete { needed: size });
    }
    Ok((buf[2], &buf[HEADER_LEN..size], size))
}

/// Accumulates bytes from a stream and yields whole packets (type byte and payload).
/// Holds at most one packet's worth of bytes (65,535) plus what one read added.
#[derive(Default, Debug)]
pub struct Framer {
    buf: Vec<u8>,
}

impl Framer {
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends bytes read from the stream.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next whole packet, if one is there: `Ok(None)` asks for more bytes;
    /// `Err(BadSize)` means the stream cannot be framed any more.
    pub fn next_packet(&mut self) -> Result<Option<(u8, Vec<u8>)>, DecodeError> {
        match split_packet(&self.buf) {
            Ok((k, payload, used)) => {
                let payload = payload.to_vec();
                self.buf.drain(..used);
                Ok(Some((k, payload)))
            }
            Err(DecodeError::Incomplete { .. }) => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// Bytes held that do not yet form a packet.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }
}
