//! Decoding of SocketCAN error frames (linux/can/error.h) into a plain, `Copy` summary.
//!
//! Error frames carry the error class in the CAN ID (with `CAN_ERR_FLAG`) and details in the 8
//! data bytes. The loop only needs a few facts (bus-off, error-passive, restarted, overflow) and
//! must not allocate, so this decoder is hand-written over the raw bits; the telemetry thread
//! can print the full socketcan [`socketcan::CanError`] for humans.

/// Error class bits (in the error frame's ID).
pub mod class {
    /// TX timeout (by netdevice driver).
    pub const TX_TIMEOUT: u32 = 0x001;
    /// Lost arbitration (`data[0]` = bit).
    pub const LOST_ARBITRATION: u32 = 0x002;
    /// Controller problems (`data[1]`).
    pub const CONTROLLER: u32 = 0x004;
    /// Protocol violations (`data[2]`, `data[3]`).
    pub const PROTOCOL: u32 = 0x008;
    /// Transceiver status (`data[4]`).
    pub const TRANSCEIVER: u32 = 0x010;
    /// No ACK on transmission.
    pub const NO_ACK: u32 = 0x020;
    /// Bus off.
    pub const BUS_OFF: u32 = 0x040;
    /// Bus error (may flood).
    pub const BUS_ERROR: u32 = 0x080;
    /// Controller restarted.
    pub const RESTARTED: u32 = 0x100;
    /// TX/RX error counters in `data[6]`, `data[7]`.
    pub const COUNTERS: u32 = 0x200;
}

/// Controller status bits (`data[1]` with [`class::CONTROLLER`]).
pub mod controller {
    /// RX buffer overflow.
    pub const RX_OVERFLOW: u8 = 0x01;
    /// TX buffer overflow.
    pub const TX_OVERFLOW: u8 = 0x02;
    /// Reached warning level for RX errors.
    pub const RX_WARNING: u8 = 0x04;
    /// Reached warning level for TX errors.
    pub const TX_WARNING: u8 = 0x08;
    /// Reached error-passive status RX.
    pub const RX_PASSIVE: u8 = 0x10;
    /// Reached error-passive status TX.
    pub const TX_PASSIVE: u8 = 0x20;
    /// Recovered to error-active state.
    pub const ACTIVE: u8 = 0x40;
}

/// What an error frame says, as plain flags.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusError {
    /// Raw error class bits.
    pub class: u32,
    /// Raw controller status byte (`data[1]`).
    pub controller: u8,
    /// TX error counter, if reported.
    pub tx_errors: Option<u8>,
    /// RX error counter, if reported.
    pub rx_errors: Option<u8>,
}

impl BusError {
    /// Decodes an error frame's class bits (its ID without flags) and data.
    pub fn decode(class_bits: u32, data: &[u8]) -> BusError {
        let byte = |i: usize| data.get(i).copied().unwrap_or(0);
        let counters = class_bits & class::COUNTERS != 0;
        BusError {
            class: class_bits & 0x1FFF_FFFF,
            controller: if class_bits & class::CONTROLLER != 0 {
                byte(1)
            } else {
                0
            },
            tx_errors: counters.then(|| byte(6)),
            rx_errors: counters.then(|| byte(7)),
        }
    }

    /// The controller went bus-off: nothing is sent or received until it restarts.
    pub fn is_bus_off(&self) -> bool {
        self.class & class::BUS_OFF != 0
    }

    /// The controller restarted after bus-off.
    pub fn is_restarted(&self) -> bool {
        self.class & class::RESTARTED != 0
    }

    /// Error-passive reached (RX or TX).
    pub fn is_error_passive(&self) -> bool {
        self.controller & (controller::RX_PASSIVE | controller::TX_PASSIVE) != 0
    }

    /// Frames were lost in a controller buffer.
    pub fn is_overflow(&self) -> bool {
        self.controller & (controller::RX_OVERFLOW | controller::TX_OVERFLOW) != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bus_off_frame() {
        // ID 0x20000040 (CAN_ERR_FLAG | CAN_ERR_BUSOFF), no data
        let e = BusError::decode(0x2000_0040 & 0x1FFF_FFFF, &[0; 8]);
        assert!(e.is_bus_off());
        assert!(!e.is_restarted());
        assert_eq!(e.tx_errors, None);
    }

    #[test]
    fn controller_passive_with_counters() {
        // class CRTL | CNT = 0x204; data[1] = TX_PASSIVE; counters tx 128, rx 5
        let e = BusError::decode(0x204, &[0x00, 0x20, 0x00, 0x00, 0x00, 0x00, 0x80, 0x05]);
        assert!(e.is_error_passive());
        assert!(!e.is_overflow());
        assert_eq!((e.tx_errors, e.rx_errors), (Some(128), Some(5)));
        let o = BusError::decode(0x004, &[0x00, 0x01]);
        assert!(o.is_overflow());
        // data[1] is only meaningful with the controller class
        assert_eq!(BusError::decode(0x008, &[0x00, 0x01]).controller, 0);
    }

    #[test]
    fn restarted_frame() {
        let e = BusError::decode(0x100, &[]);
        assert!(e.is_restarted() && !e.is_bus_off());
    }
}
