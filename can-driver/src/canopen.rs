//! CANopen (CiA 301) communication objects as pure encode/decode over `embedded_can` frames:
//! NMT, SYNC, heartbeat, EMCY, and PDOs with configurable mappings.
//!
//! Nothing here touches a socket. Encoders build frames of any type implementing
//! [`embedded_can::Frame`]; decoders read any such frame and return `None` for a frame that is
//! not theirs.

use embedded_can::{Frame, Id, StandardId};

/// COB-ID of NMT commands.
pub const NMT_ID: u16 = 0x000;
/// Default COB-ID of SYNC (CiA 301).
pub const SYNC_ID: u16 = 0x080;
/// Base of the EMCY COB-IDs (0x080 + node id).
pub const EMCY_BASE: u16 = 0x080;
/// Base of the heartbeat / boot-up COB-IDs (0x700 + node id).
pub const HEARTBEAT_BASE: u16 = 0x700;

/// Default COB-ID of TPDO `n` (1..=4) of node `node`: 0x180, 0x280, 0x380, 0x480 + node.
pub fn default_tpdo_id(n: u8, node: u8) -> u16 {
    0x080 + 0x100 * n as u16 + node as u16
}

/// Default COB-ID of RPDO `n` (1..=4) of node `node`: 0x200, 0x300, 0x400, 0x500 + node.
pub fn default_rpdo_id(n: u8, node: u8) -> u16 {
    0x100 + 0x100 * n as u16 + node as u16
}

/// Builds a classic data frame with an 11-bit identifier. Panics never: `id` is masked to 11
/// bits and `data` must be at most 8 bytes (callers pass fixed-size buffers).
pub fn std_frame<F: Frame>(id: u16, data: &[u8]) -> F {
    let id = StandardId::new(id & 0x7FF).unwrap_or(StandardId::ZERO);
    // F::new fails only for more than 8 bytes, which no caller passes
    F::new(id, &data[..data.len().min(8)]).unwrap_or_else(|| unreachable_frame())
}

#[cold]
fn unreachable_frame<F: Frame>() -> F {
    // a zero-length frame can always be built
    match F::new(StandardId::ZERO, &[]) {
        Some(f) => f,
        None => unreachable!("embedded_can::Frame::new rejected an empty frame"),
    }
}

/// The 11-bit identifier of a data frame, or `None` for extended and remote frames.
pub fn std_id<F: Frame>(frame: &F) -> Option<u16> {
    match frame.id() {
        Id::Standard(id) if !frame.is_remote_frame() => Some(id.as_raw()),
        _ => None,
    }
}

/// An NMT command (CiA 301, COB-ID 0x000, data `[command, node]`; node 0 = all nodes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NmtCommand {
    /// Start remote node: to Operational (0x01).
    Start,
    /// Stop remote node: to Stopped (0x02).
    Stop,
    /// Enter pre-operational (0x80).
    EnterPreOperational,
    /// Reset node (0x81).
    ResetNode,
    /// Reset communication (0x82).
    ResetCommunication,
}

impl NmtCommand {
    /// The command specifier byte.
    pub fn code(self) -> u8 {
        match self {
            NmtCommand::Start => 0x01,
            NmtCommand::Stop => 0x02,
            NmtCommand::EnterPreOperational => 0x80,
            NmtCommand::ResetNode => 0x81,
            NmtCommand::ResetCommunication => 0x82,
        }
    }

    /// Encodes the command for `node` (0 = broadcast).
    pub fn encode<F: Frame>(self, node: u8) -> F {
        std_frame(NMT_ID, &[self.code(), node])
    }

    /// Decodes an NMT frame into (command, node).
    pub fn decode<F: Frame>(frame: &F) -> Option<(NmtCommand, u8)> {
        if std_id(frame)? != NMT_ID || frame.dlc() != 2 {
            return None;
        }
        let d = frame.data();
        let cmd = match d[0] {
            0x01 => NmtCommand::Start,
            0x02 => NmtCommand::Stop,
            0x80 => NmtCommand::EnterPreOperational,
            0x81 => NmtCommand::ResetNode,
            0x82 => NmtCommand::ResetCommunication,
            _ => return None,
        };
        Some((cmd, d[1]))
    }
}

/// The NMT state of a node as its heartbeat reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NmtState {
    /// Boot-up message (0x00): the node has just (re)started and is pre-operational.
    BootUp,
    /// Stopped (0x04).
    Stopped,
    /// Operational (0x05): PDOs are exchanged.
    Operational,
    /// Pre-operational (0x7F).
    PreOperational,
}

impl NmtState {
    /// The heartbeat state byte.
    pub fn code(self) -> u8 {
        match self {
            NmtState::BootUp => 0x00,
            NmtState::Stopped => 0x04,
            NmtState::Operational => 0x05,
            NmtState::PreOperational => 0x7F,
        }
    }
}

/// Heartbeat producer frame of `node` in `state` (COB-ID 0x700 + node, one byte).
pub fn encode_heartbeat<F: Frame>(node: u8, state: NmtState) -> F {
    std_frame(HEARTBEAT_BASE + node as u16, &[state.code()])
}

/// Decodes a heartbeat or boot-up frame into (node, state).
pub fn decode_heartbeat<F: Frame>(frame: &F) -> Option<(u8, NmtState)> {
    let id = std_id(frame)?;
    if !(HEARTBEAT_BASE + 1..=HEARTBEAT_BASE + 127).contains(&id) || frame.dlc() != 1 {
        return None;
    }
    let state = match frame.data()[0] & 0x7F {
        0x00 => NmtState::BootUp,
        0x04 => NmtState::Stopped,
        0x05 => NmtState::Operational,
        0x7F => NmtState::PreOperational,
        _ => return None,
    };
    Some(((id - HEARTBEAT_BASE) as u8, state))
}

/// SYNC frame (no data; the optional counter of CiA 301 is not used).
pub fn encode_sync<F: Frame>(cob_id: u16) -> F {
    std_frame(cob_id, &[])
}

/// True for a SYNC frame on `cob_id` (with or without the counter byte).
pub fn is_sync<F: Frame>(frame: &F, cob_id: u16) -> bool {
    std_id(frame) == Some(cob_id) && frame.dlc() <= 1
}

/// An emergency message (EMCY, COB-ID 0x080 + node).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Emergency {
    /// Node that sent it.
    pub node: u8,
    /// Emergency error code (0x0000 = error reset / no error; CiA 402 uses 0x2310 over-current,
    /// 0x3210 over-voltage, 0x4310 drive temperature, 0x7305 encoder, 0x8611 following error...).
    pub code: u16,
    /// Error register (object 0x1001).
    pub register: u8,
}

impl Emergency {
    /// Encodes the 8-byte EMCY frame.
    pub fn encode<F: Frame>(&self) -> F {
        let c = self.code.to_le_bytes();
        std_frame(
            EMCY_BASE + self.node as u16,
            &[c[0], c[1], self.register, 0, 0, 0, 0, 0],
        )
    }

    /// Decodes an EMCY frame (IDs 0x081..=0x0FF with 8 bytes).
    pub fn decode<F: Frame>(frame: &F) -> Option<Emergency> {
        let id = std_id(frame)?;
        if !(EMCY_BASE + 1..=EMCY_BASE + 127).contains(&id) || frame.dlc() != 8 {
            return None;
        }
        let d = frame.data();
        Some(Emergency {
            node: (id - EMCY_BASE) as u8,
            code: u16::from_le_bytes([d[0], d[1]]),
            register: d[2],
        })
    }
}

/// One PDO mapping entry in the CiA 301 format `0xIIIISSLL`: object index, subindex, length in
/// bits (e.g. 0x60400010 = controlword 0x6040:00, 16 bits).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MapEntry(pub u32);

impl MapEntry {
    /// Builds the entry for `index:subindex` of `bits` bits.
    pub const fn new(index: u16, subindex: u8, bits: u8) -> MapEntry {
        MapEntry(((index as u32) << 16) | ((subindex as u32) << 8) | bits as u32)
    }
    /// Object index.
    pub fn index(self) -> u16 {
        (self.0 >> 16) as u16
    }
    /// Object subindex.
    pub fn subindex(self) -> u8 {
        (self.0 >> 8) as u8
    }
    /// Length in bits.
    pub fn bits(self) -> u8 {
        self.0 as u8
    }
}

/// The CiA 402 objects this crate reads and writes through PDOs.
pub mod objects {
    use super::MapEntry;
    /// 0x6040 controlword, u16.
    pub const CONTROLWORD: MapEntry = MapEntry::new(0x6040, 0, 16);
    /// 0x6041 statusword, u16.
    pub const STATUSWORD: MapEntry = MapEntry::new(0x6041, 0, 16);
    /// 0x6071 target torque, i16, per mille of rated torque (0x6076).
    pub const TARGET_TORQUE: MapEntry = MapEntry::new(0x6071, 0, 16);
    /// 0x6077 torque actual value, i16, per mille of rated torque.
    pub const TORQUE_ACTUAL: MapEntry = MapEntry::new(0x6077, 0, 16);
    /// 0x6064 position actual value, i32, encoder counts.
    pub const POSITION_ACTUAL: MapEntry = MapEntry::new(0x6064, 0, 32);
    /// 0x606C velocity actual value, i32.
    pub const VELOCITY_ACTUAL: MapEntry = MapEntry::new(0x606C, 0, 32);
    /// 0x6060 modes of operation, i8 (10 = cyclic synchronous torque).
    pub const MODES_OF_OPERATION: MapEntry = MapEntry::new(0x6060, 0, 8);
}

/// Why a PDO mapping was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum MappingError {
    /// An entry's length is not a whole number of bytes (or is 0).
    #[error("entry {entry} (0x{raw:08X}): length must be 8, 16, 24 or 32 bits")]
    BadLength {
        /// position in the mapping
        entry: usize,
        /// raw entry
        raw: u32,
    },
    /// The entries add up to more than 8 bytes.
    #[error("mapped objects take {bytes} bytes; a classic CAN PDO holds at most 8")]
    TooLong {
        /// total length
        bytes: usize,
    },
    /// A required object is missing.
    #[error("must map object 0x{index:04X}:{subindex:02X} ({name})")]
    Missing {
        /// object index
        index: u16,
        /// object subindex
        subindex: u8,
        /// its name
        name: &'static str,
    },
    /// A required object is mapped with the wrong length.
    #[error("object 0x{index:04X} must be mapped with {want} bits, not {got}")]
    WrongLength {
        /// object index
        index: u16,
        /// required length
        want: u8,
        /// configured length
        got: u8,
    },
    /// An object appears twice.
    #[error("object 0x{index:04X}:{subindex:02X} is mapped twice")]
    Duplicate {
        /// object index
        index: u16,
        /// object subindex
        subindex: u8,
    },
}

/// A PDO's mapping resolved to byte offsets, ready for allocation-free encoding and decoding.
/// Multi-byte values are little-endian, as CANopen sends them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PdoLayout {
    entries: [MapEntry; 8],
    offsets: [u8; 8],
    count: u8,
    len: u8,
}

impl PdoLayout {
    /// Resolves `entries` (in PDO order).
    pub fn new(entries: &[MapEntry]) -> Result<PdoLayout, MappingError> {
        let mut layout = PdoLayout {
            entries: [MapEntry(0); 8],
            offsets: [0; 8],
            count: 0,
            len: 0,
        };
        let mut offset = 0usize;
        for (i, &e) in entries.iter().enumerate() {
            if !matches!(e.bits(), 8 | 16 | 24 | 32) {
                return Err(MappingError::BadLength { entry: i, raw: e.0 });
            }
            if entries[..i]
                .iter()
                .any(|o| o.index() == e.index() && o.subindex() == e.subindex())
            {
                return Err(MappingError::Duplicate {
                    index: e.index(),
                    subindex: e.subindex(),
                });
            }
            let bytes = e.bits() as usize / 8;
            if offset + bytes > 8 || i >= 8 {
                let total = entries.iter().map(|e| e.bits() as usize / 8).sum();
                return Err(MappingError::TooLong { bytes: total });
            }
            layout.entries[i] = e;
            layout.offsets[i] = offset as u8;
            offset += bytes;
        }
        layout.count = entries.len() as u8;
        layout.len = offset as u8;
        Ok(layout)
    }

    /// Checks that `object` is mapped with its full length.
    pub fn require(&self, object: MapEntry, name: &'static str) -> Result<(), MappingError> {
        match self.find(object) {
            None => Err(MappingError::Missing {
                index: object.index(),
                subindex: object.subindex(),
                name,
            }),
            Some(i) if self.entries[i].bits() != object.bits() => Err(MappingError::WrongLength {
                index: object.index(),
                want: object.bits(),
                got: self.entries[i].bits(),
            }),
            Some(_) => Ok(()),
        }
    }

    fn find(&self, object: MapEntry) -> Option<usize> {
        self.entries[..self.count as usize]
            .iter()
            .position(|e| e.index() == object.index() && e.subindex() == object.subindex())
    }

    /// Length of the PDO in bytes.
    pub fn len(&self) -> usize {
        self.len as usize
    }

    /// True for an empty mapping.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The mapping entries in PDO order.
    pub fn entries(&self) -> &[MapEntry] {
        &self.entries[..self.count as usize]
    }

    /// Writes `value` (its low `bits` bits, little-endian) into `buf` where `object` is mapped;
    /// does nothing if it is not mapped.
    pub fn put(&self, buf: &mut [u8; 8], object: MapEntry, value: u32) {
        if let Some(i) = self.find(object) {
            let (o, n) = (
                self.offsets[i] as usize,
                self.entries[i].bits() as usize / 8,
            );
            buf[o..o + n].copy_from_slice(&value.to_le_bytes()[..n]);
        }
    }

    /// Reads `object` from PDO data (sign-extended from its mapped length), or `None` if it is
    /// not mapped or `data` is too short.
    pub fn get(&self, data: &[u8], object: MapEntry) -> Option<i64> {
        let i = self.find(object)?;
        let (o, n) = (
            self.offsets[i] as usize,
            self.entries[i].bits() as usize / 8,
        );
        let bytes = data.get(o..o + n)?;
        let mut raw = [0u8; 8];
        raw[..n].copy_from_slice(bytes);
        let v = u64::from_le_bytes(raw);
        let shift = 64 - 8 * n as u32;
        Some(((v << shift) as i64) >> shift)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socketcan::CanFrame;

    fn bytes(f: &CanFrame) -> (u16, Vec<u8>) {
        (std_id(f).unwrap(), f.data().to_vec())
    }

    #[test]
    fn nmt_frames_byte_by_byte() {
        let f: CanFrame = NmtCommand::Start.encode(0);
        assert_eq!(bytes(&f), (0x000, vec![0x01, 0x00]));
        let f: CanFrame = NmtCommand::EnterPreOperational.encode(3);
        assert_eq!(bytes(&f), (0x000, vec![0x80, 0x03]));
        let f: CanFrame = NmtCommand::ResetCommunication.encode(127);
        assert_eq!(bytes(&f), (0x000, vec![0x82, 0x7F]));
        let raw = CanFrame::new(StandardId::new(0).unwrap(), &[0x02, 0x05]).unwrap();
        assert_eq!(NmtCommand::decode(&raw), Some((NmtCommand::Stop, 5)));
        let bad = CanFrame::new(StandardId::new(0).unwrap(), &[0x03, 0x05]).unwrap();
        assert_eq!(NmtCommand::decode(&bad), None);
    }

    #[test]
    fn sync_and_heartbeat_byte_by_byte() {
        let f: CanFrame = encode_sync(SYNC_ID);
        assert_eq!(bytes(&f), (0x080, vec![]));
        assert!(is_sync(&f, 0x080));
        assert!(!is_sync(&f, 0x081));
        let f: CanFrame = encode_heartbeat(2, NmtState::Operational);
        assert_eq!(bytes(&f), (0x702, vec![0x05]));
        let boot = CanFrame::new(StandardId::new(0x701).unwrap(), &[0x00]).unwrap();
        assert_eq!(decode_heartbeat(&boot), Some((1, NmtState::BootUp)));
        let pre = CanFrame::new(StandardId::new(0x77F).unwrap(), &[0x7F]).unwrap();
        assert_eq!(
            decode_heartbeat(&pre),
            Some((127, NmtState::PreOperational))
        );
        // toggle bit (node guarding) is ignored
        let tog = CanFrame::new(StandardId::new(0x705).unwrap(), &[0x85]).unwrap();
        assert_eq!(decode_heartbeat(&tog), Some((5, NmtState::Operational)));
        let not = CanFrame::new(StandardId::new(0x700).unwrap(), &[0x05]).unwrap();
        assert_eq!(decode_heartbeat(&not), None);
    }

    #[test]
    fn emcy_byte_by_byte() {
        let e = Emergency {
            node: 1,
            code: 0x2310,
            register: 0x03,
        };
        let f: CanFrame = e.encode();
        assert_eq!(bytes(&f), (0x081, vec![0x10, 0x23, 0x03, 0, 0, 0, 0, 0]));
        assert_eq!(Emergency::decode(&f), Some(e));
        // SYNC (0x080) is not an EMCY
        let s: CanFrame = encode_sync(0x080);
        assert_eq!(Emergency::decode(&s), None);
    }

    #[test]
    fn default_cob_ids_of_cia301() {
        assert_eq!(default_tpdo_id(1, 1), 0x181);
        assert_eq!(default_tpdo_id(2, 1), 0x281);
        assert_eq!(default_tpdo_id(4, 127), 0x4FF);
        assert_eq!(default_rpdo_id(1, 1), 0x201);
        assert_eq!(default_rpdo_id(3, 2), 0x402);
        assert_eq!(default_rpdo_id(4, 127), 0x57F);
    }

    #[test]
    fn pdo_layout_puts_and_gets_little_endian() {
        use objects::*;
        let l = PdoLayout::new(&[STATUSWORD, POSITION_ACTUAL, TORQUE_ACTUAL]).unwrap();
        assert_eq!(l.len(), 8);
        let mut buf = [0u8; 8];
        l.put(&mut buf, STATUSWORD, 0x0237);
        l.put(&mut buf, POSITION_ACTUAL, (-2i32) as u32);
        l.put(&mut buf, TORQUE_ACTUAL, 1000);
        assert_eq!(buf, [0x37, 0x02, 0xFE, 0xFF, 0xFF, 0xFF, 0xE8, 0x03]);
        assert_eq!(l.get(&buf, STATUSWORD), Some(0x0237));
        assert_eq!(l.get(&buf, POSITION_ACTUAL), Some(-2));
        assert_eq!(l.get(&buf, TORQUE_ACTUAL), Some(1000));
        assert_eq!(l.get(&buf, CONTROLWORD), None);
        assert_eq!(l.get(&buf[..4], POSITION_ACTUAL), None);
        l.require(STATUSWORD, "statusword").unwrap();
        assert!(matches!(
            l.require(CONTROLWORD, "controlword"),
            Err(MappingError::Missing { index: 0x6040, .. })
        ));
    }

    #[test]
    fn pdo_layout_rejects_bad_mappings() {
        use objects::*;
        assert!(matches!(
            PdoLayout::new(&[POSITION_ACTUAL, POSITION_ACTUAL]),
            Err(MappingError::Duplicate { index: 0x6064, .. })
        ));
        assert!(matches!(
            PdoLayout::new(&[POSITION_ACTUAL, VELOCITY_ACTUAL, STATUSWORD]),
            Err(MappingError::TooLong { bytes: 10 })
        ));
        assert!(matches!(
            PdoLayout::new(&[MapEntry(0x6040_0011)]),
            Err(MappingError::BadLength { entry: 0, .. })
        ));
        let short = PdoLayout::new(&[MapEntry::new(0x6064, 0, 16)]).unwrap();
        assert!(matches!(
            short.require(POSITION_ACTUAL, "position actual"),
            Err(MappingError::WrongLength {
                want: 32,
                got: 16,
                ..
            })
        ));
    }
}
