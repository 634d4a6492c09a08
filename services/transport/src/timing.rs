//! Our timing attachment on a scan's zenoh sample (issue 13's latency stages).

/// When one of our scans was received and sent, carried as the sample's zenoh attachment
/// (the `RangeScan` wire format stays as it is; a foreign publisher simply sends none):
/// `OTM1`, then the frame's receipt and the put, each `u64` little-endian nanoseconds since
/// the UNIX epoch on the robot's clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timing {
    /// The ranger (or trainer) took the frame out of shared memory.
    pub received_ns: u64,
    /// It put the scan.
    pub published_ns: u64,
}

const TIMING_TAG: &[u8; 4] = b"OTM1";

impl Timing {
    /// The attachment bytes.
    pub fn to_bytes(self) -> [u8; 20] {
        let mut out = [0u8; 20];
        out[..4].copy_from_slice(TIMING_TAG);
        out[4..12].copy_from_slice(&self.received_ns.to_le_bytes());
        out[12..].copy_from_slice(&self.published_ns.to_le_bytes());
        out
    }

    /// Reads an attachment; `None` for anything else (no attachment, a foreign one).
    pub(crate) fn of_attachment(attachment: Option<&zenoh::bytes::ZBytes>) -> Option<Self> {
        let attachment = attachment?;
        if attachment.len() != 20 {
            return None; // checked before the copy: a foreign attachment may be of any size
        }
        let bytes = attachment.to_bytes();
        if &bytes[..4] != TIMING_TAG {
            return None;
        }
        let u64_at = |at: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&bytes[at..at + 8]);
            u64::from_le_bytes(b)
        };
        Some(Self {
            received_ns: u64_at(4),
            published_ns: u64_at(12),
        })
    }
}
