//! Plan and result messages as bytes, for transports that carry bytes rather than
//! shared memory (Zenoh, [`pgcem-zenoh`]).
//!
//! A frame is, in this order:
//! 1. a small versioned [`FrameHeader`], postcard-encoded: magic `PGCM`, the frame
//!    layout version, the sender's [`PROTOCOL_VERSION`], the message kind, the
//!    header's byte length and the payload's element count;
//! 2. the message header ([`PlanHeader`] or [`ResultHeader`]) as its `#[repr(C)]`
//!    bytes (the types have no padding, checked by `bytemuck::Pod`);
//! 3. the payload as little-endian `f32` (plans) or `f64` (results), no JSON, no
//!    per-element framing.
//!
//! A frame of a peer with another protocol version decodes to a header that holds
//! only that peer's `version` (every other field zero, empty payload): its layout
//! may differ, so nothing else is read, and the receiver refuses it through the
//! usual [`crate::wire::check_version`] with both versions named.
//!
//! The header bytes are native-endian: on the little-endian hosts this crate builds
//! for they are little-endian, like the payload.

#[cfg(target_endian = "big")]
compile_error!(
    "pgcem's byte frames carry #[repr(C)] headers as little-endian bytes: big-endian hosts are not supported"
);

use serde::{Deserialize, Serialize};

use crate::wire::{PlanHeader, ResultHeader, PROTOCOL_VERSION};

/// First bytes of every frame.
pub const FRAME_MAGIC: [u8; 4] = *b"PGCM";
/// Version of the frame layout itself (not of the messages: [`PROTOCOL_VERSION`]).
pub const FRAME_VERSION: u16 = 1;

/// What a frame carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum FrameKind {
    Plan,
    Result,
}

/// The frame's own header; see the module documentation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameHeader {
    pub magic: [u8; 4],
    pub frame_version: u16,
    pub protocol_version: u32,
    pub kind: FrameKind,
    /// Bytes of the message header that follows.
    pub header_len: u32,
    /// Number of payload values (`f32` for plans, `f64` for results).
    pub payload_len: u32,
}

/// Why bytes are not a frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("not a pgcem frame ({0})")]
    NotAFrame(String),
    #[error("frame layout version {theirs}, this build reads version {FRAME_VERSION}")]
    FrameVersion { theirs: u16 },
    #[error("expected a {expected:?} frame, got a {got:?} frame")]
    Kind { expected: FrameKind, got: FrameKind },
    #[error("malformed frame: {0}")]
    Malformed(String),
}

/// A decoded plan message.
#[derive(Clone, Debug)]
pub struct PlanFrame {
    pub header: PlanHeader,
    pub samples: Vec<f32>,
}

/// A decoded result message: `values` is `costs ++ violations`.
#[derive(Clone, Debug)]
pub struct ResultFrame {
    pub header: ResultHeader,
    pub values: Vec<f64>,
}

/// Appends the frame of a plan message to `out` (cleared first).
pub fn encode_plan(header: &PlanHeader, samples: &[f32], out: &mut Vec<u8>) {
    encode(FrameKind::Plan, bytemuck::bytes_of(header), samples.len(), out);
    out.reserve(4 * samples.len());
    for v in samples {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Appends the frame of a result message with payload `costs ++ violations` to `out`
/// (cleared first).
pub fn encode_result(header: &ResultHeader, costs: &[f64], violations: &[f64], out: &mut Vec<u8>) {
    encode(FrameKind::Result, bytemuck::bytes_of(header), costs.len() + violations.len(), out);
    out.reserve(8 * (costs.len() + violations.len()));
    for v in costs.iter().chain(violations) {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

fn encode(kind: FrameKind, header: &[u8], payload_len: usize, out: &mut Vec<u8>) {
    out.clear();
    let frame = FrameHeader {
        magic: FRAME_MAGIC,
        frame_version: FRAME_VERSION,
        protocol_version: PROTOCOL_VERSION,
        kind,
        header_len: header.len() as u32,
        payload_len: payload_len as u32,
    };
    // Writing a few integers into a Vec cannot fail.
    postcard::to_io(&frame, &mut *out).expect("postcard writes into a Vec");
    out.extend_from_slice(header);
}

/// Decodes a plan frame (see the module documentation for other versions).
pub fn decode_plan(bytes: &[u8]) -> Result<PlanFrame, FrameError> {
    let Some((header, payload)) = split::<PlanHeader>(bytes, FrameKind::Plan, 4)? else {
        return Ok(PlanFrame { header: other_version_plan(bytes)?, samples: Vec::new() });
    };
    let samples = payload.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
    Ok(PlanFrame { header, samples })
}

/// Decodes a result frame (see the module documentation for other versions).
pub fn decode_result(bytes: &[u8]) -> Result<ResultFrame, FrameError> {
    let Some((header, payload)) = split::<ResultHeader>(bytes, FrameKind::Result, 8)? else {
        let mut header: ResultHeader = bytemuck::Zeroable::zeroed();
        header.version = read_frame_header(bytes)?.0.protocol_version;
        return Ok(ResultFrame { header, values: Vec::new() });
    };
    let values = payload.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect();
    Ok(ResultFrame { header, values })
}

fn other_version_plan(bytes: &[u8]) -> Result<PlanHeader, FrameError> {
    let mut header: PlanHeader = bytemuck::Zeroable::zeroed();
    header.version = read_frame_header(bytes)?.0.protocol_version;
    Ok(header)
}

fn read_frame_header(bytes: &[u8]) -> Result<(FrameHeader, &[u8]), FrameError> {
    if bytes.len() < FRAME_MAGIC.len() || bytes[..FRAME_MAGIC.len()] != FRAME_MAGIC {
        return Err(FrameError::NotAFrame("no PGCM magic".into()));
    }
    let (frame, rest) = postcard::take_from_bytes::<FrameHeader>(bytes)
        .map_err(|e| FrameError::NotAFrame(format!("unreadable frame header: {e}")))?;
    if frame.frame_version != FRAME_VERSION {
        return Err(FrameError::FrameVersion { theirs: frame.frame_version });
    }
    Ok((frame, rest))
}

/// The header and the payload bytes of a frame of `kind` with `width`-byte values;
/// `None` for a frame of another protocol version.
fn split<H: bytemuck::Pod>(
    bytes: &[u8],
    kind: FrameKind,
    width: usize,
) -> Result<Option<(H, &[u8])>, FrameError> {
    let (frame, rest) = read_frame_header(bytes)?;
    if frame.kind != kind {
        return Err(FrameError::Kind { expected: kind, got: frame.kind });
    }
    if frame.protocol_version != PROTOCOL_VERSION {
        return Ok(None);
    }
    let header_len = std::mem::size_of::<H>();
    let payload_bytes = frame.payload_len as usize * width;
    if frame.header_len as usize != header_len || rest.len() != header_len + payload_bytes {
        return Err(FrameError::Malformed(format!(
            "header of {} bytes and {} payload values ({} bytes in all after the frame header), \
             expected a {header_len}-byte header",
            frame.header_len,
            frame.payload_len,
            rest.len()
        )));
    }
    let header = bytemuck::pod_read_unaligned(&rest[..header_len]);
    Ok(Some((header, &rest[header_len..])))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{PlanKind, ResultKind};

    fn plan() -> (PlanHeader, Vec<f32>) {
        let mut h = PlanHeader {
            kind: PlanKind::Batch as u32,
            batch_id: 42,
            n_samples: 2,
            horizon: 3,
            ..Default::default()
        };
        h.x0[0] = -0.125;
        h.x0[5] = f64::from_bits(0x7ff0_0000_0000_0001); // a NaN payload survives bit for bit
        let samples: Vec<f32> = (0..2 * 3 * 7).map(|i| i as f32 * 0.5 - 3.0).collect();
        (h, samples)
    }

    #[test]
    fn a_plan_comes_back_bit_for_bit() {
        let (h, samples) = plan();
        let mut bytes = Vec::new();
        encode_plan(&h, &samples, &mut bytes);
        let back = decode_plan(&bytes).unwrap();
        assert_eq!(bytemuck::bytes_of(&back.header), bytemuck::bytes_of(&h));
        assert_eq!(back.samples, samples);
        // header + 4 bytes per value + a frame header of a few bytes
        let body = std::mem::size_of::<PlanHeader>() + 4 * samples.len();
        assert!(bytes.len() > body && bytes.len() <= body + 24, "{} bytes", bytes.len());
    }

    #[test]
    fn a_result_comes_back_with_costs_then_violations() {
        let h =
            ResultHeader { kind: ResultKind::Result as u32, batch_id: 7, n_samples: 2, ..Default::default() };
        let mut bytes = Vec::new();
        encode_result(&h, &[1.5, f64::INFINITY], &[0.0, -2.25], &mut bytes);
        let back = decode_result(&bytes).unwrap();
        assert_eq!(bytemuck::bytes_of(&back.header), bytemuck::bytes_of(&h));
        assert_eq!(back.values, vec![1.5, f64::INFINITY, 0.0, -2.25]);
    }

    #[test]
    fn the_payload_is_little_endian_after_the_header() {
        let (h, samples) = plan();
        let mut bytes = Vec::new();
        encode_plan(&h, &samples, &mut bytes);
        let first = bytes.len() - 4 * samples.len();
        assert_eq!(bytes[first..first + 4], samples[0].to_le_bytes());
    }

    #[test]
    fn another_protocol_version_reads_as_only_its_version() {
        let (h, samples) = plan();
        let mut bytes = Vec::new();
        encode_plan(&h, &samples, &mut bytes);
        // the protocol version is the varint right after magic (4 bytes) and the
        // frame version (1 byte): make it PROTOCOL_VERSION + 1 (one byte either way)
        assert_eq!(bytes[5] as u32, PROTOCOL_VERSION);
        bytes[5] = (PROTOCOL_VERSION + 1) as u8;
        let back = decode_plan(&bytes).unwrap();
        assert_eq!(back.header.version, PROTOCOL_VERSION + 1);
        assert_eq!(back.header.batch_id, 0);
        assert!(back.samples.is_empty());
        let err = crate::wire::check_version(back.header.version, "worker", "planner").unwrap_err();
        assert!(err.to_string().contains(&(PROTOCOL_VERSION + 1).to_string()), "{err}");
    }

    #[test]
    fn broken_frames_are_errors_not_panics() {
        let (h, samples) = plan();
        let mut bytes = Vec::new();
        encode_plan(&h, &samples, &mut bytes);
        assert!(matches!(decode_plan(b"JSON{}"), Err(FrameError::NotAFrame(_))));
        assert!(matches!(decode_plan(&bytes[..bytes.len() - 1]), Err(FrameError::Malformed(_))));
        assert!(matches!(decode_plan(&bytes[..8]), Err(FrameError::Malformed(_) | FrameError::NotAFrame(_))));
        assert!(matches!(decode_result(&bytes), Err(FrameError::Kind { .. })));
        let mut newer = bytes.clone();
        newer[4] = 9; // frame version
        assert_eq!(decode_plan(&newer).unwrap_err(), FrameError::FrameVersion { theirs: 9 });
    }
}
