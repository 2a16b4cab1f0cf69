//! CiA 402 (CANopen device profile for drives) power state machine.
//!
//! Pure data: the statusword (0x6041) decodes into a [`State`], the controlword (0x6040) into a
//! [`Command`]. The host side ([`next_enable_controlword`], [`disable_controlword`]) chooses the
//! controlword that walks a drive towards "Operation enabled" or back out of it, one transition
//! per cycle, driven only by the statusword the drive last reported. The device side
//! ([`State::apply`]) is the drive's half, used by the virtual drive.

/// Controlword values of the device control commands (CiA 402, object 0x6040).
pub mod controlword {
    /// Shutdown: transitions 2, 6, 8 (to "Ready to switch on").
    pub const SHUTDOWN: u16 = 0x0006;
    /// Switch on: transition 3 (to "Switched on"); also "Disable operation" (transition 5).
    pub const SWITCH_ON: u16 = 0x0007;
    /// Enable operation: transition 4 (and 16 out of "Quick stop active").
    pub const ENABLE_OPERATION: u16 = 0x000F;
    /// Disable voltage: transitions 7, 9, 10, 12 (to "Switch on disabled").
    pub const DISABLE_VOLTAGE: u16 = 0x0000;
    /// Quick stop: transition 11 (to "Quick stop active"), 7 and 10.
    pub const QUICK_STOP: u16 = 0x0002;
    /// Fault reset: transition 15 on the rising edge of bit 7.
    pub const FAULT_RESET: u16 = 0x0080;
}

/// Statusword bits (CiA 402, object 0x6041) beyond the state bits.
pub mod statusword {
    /// Bit 4: voltage enabled.
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    /// Bit 7: warning.
    pub const WARNING: u16 = 1 << 7;
    /// Bit 9: remote (controlword is processed).
    pub const REMOTE: u16 = 1 << 9;
    /// Bit 10: target reached.
    pub const TARGET_REACHED: u16 = 1 << 10;
}

/// A state of the CiA 402 power state machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    /// Initialising after power-up; the drive moves on by itself.
    NotReadyToSwitchOn,
    /// Power stage off, waiting for "Shutdown".
    SwitchOnDisabled,
    /// Waiting for "Switch on".
    ReadyToSwitchOn,
    /// Power stage on, no torque.
    SwitchedOn,
    /// Torque follows the set-point.
    OperationEnabled,
    /// Quick stop in progress or held.
    QuickStopActive,
    /// Fault reaction running; moves to Fault by itself.
    FaultReactionActive,
    /// Fault: needs a fault reset.
    Fault,
}

impl State {
    /// Decodes the state from a statusword (the masks of CiA 402 table "state coding").
    pub fn from_statusword(sw: u16) -> Option<State> {
        Some(match (sw & 0x4F, sw & 0x6F) {
            (0x00, _) => State::NotReadyToSwitchOn,
            (0x40, _) => State::SwitchOnDisabled,
            (0x0F, _) => State::FaultReactionActive,
            (0x08, _) => State::Fault,
            (_, 0x21) => State::ReadyToSwitchOn,
            (_, 0x23) => State::SwitchedOn,
            (_, 0x27) => State::OperationEnabled,
            (_, 0x07) => State::QuickStopActive,
            _ => return None,
        })
    }

    /// The statusword a drive reports in this state: the state bits plus "voltage enabled"
    /// where the power stage is on, and "remote".
    pub fn statusword(self) -> u16 {
        use statusword::{REMOTE, VOLTAGE_ENABLED};
        match self {
            State::NotReadyToSwitchOn => 0x0000,
            State::SwitchOnDisabled => 0x0040 | REMOTE,
            State::ReadyToSwitchOn => 0x0021 | REMOTE,
            State::SwitchedOn => 0x0023 | VOLTAGE_ENABLED | REMOTE,
            State::OperationEnabled => 0x0027 | VOLTAGE_ENABLED | REMOTE,
            State::QuickStopActive => 0x0007 | VOLTAGE_ENABLED | REMOTE,
            State::FaultReactionActive => 0x000F | REMOTE,
            State::Fault => 0x0008 | REMOTE,
        }
    }

    /// The device side: the state after receiving controlword `cw` when the previous one was
    /// `prev_cw` (fault reset acts on the rising edge of bit 7). Commands not allowed in a state
    /// leave it unchanged.
    pub fn apply(self, cw: u16, prev_cw: u16) -> State {
        let command = Command::decode(cw);
        let reset_edge = cw & 0x80 != 0 && prev_cw & 0x80 == 0;
        use Command as C;
        use State as S;
        match (self, command) {
            (S::NotReadyToSwitchOn, _) => S::SwitchOnDisabled,
            (S::FaultReactionActive, _) => S::Fault,
            (S::Fault, _) if reset_edge => S::SwitchOnDisabled,
            (S::Fault, _) => S::Fault,
            (_, C::FaultReset) => self,
            (S::SwitchOnDisabled, C::Shutdown) => S::ReadyToSwitchOn,
            (S::ReadyToSwitchOn, C::SwitchOn | C::EnableOperation) => S::SwitchedOn,
            (S::ReadyToSwitchOn, C::DisableVoltage | C::QuickStop) => S::SwitchOnDisabled,
            (S::SwitchedOn, C::EnableOperation) => S::OperationEnabled,
            (S::SwitchedOn, C::Shutdown) => S::ReadyToSwitchOn,
            (S::SwitchedOn, C::DisableVoltage | C::QuickStop) => S::SwitchOnDisabled,
            (S::OperationEnabled, C::SwitchOn) => S::SwitchedOn,
            (S::OperationEnabled, C::Shutdown) => S::ReadyToSwitchOn,
            (S::OperationEnabled, C::DisableVoltage) => S::SwitchOnDisabled,
            (S::OperationEnabled, C::QuickStop) => S::QuickStopActive,
            (S::QuickStopActive, C::DisableVoltage) => S::SwitchOnDisabled,
            (S::QuickStopActive, C::EnableOperation) => S::OperationEnabled,
            (s, _) => s,
        }
    }

    /// True in the states where the power stage may produce torque.
    pub fn is_powered(self) -> bool {
        matches!(self, State::OperationEnabled | State::QuickStopActive)
    }

    /// True in Fault and Fault reaction active.
    pub fn is_fault(self) -> bool {
        matches!(self, State::Fault | State::FaultReactionActive)
    }
}

/// A device control command decoded from a controlword (CiA 402 "command coding").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    /// xxxx_xxxx_0xxx_x110
    Shutdown,
    /// xxxx_xxxx_0xxx_0111 (also "Disable operation")
    SwitchOn,
    /// xxxx_xxxx_0xxx_1111
    EnableOperation,
    /// xxxx_xxxx_0xxx_xx0x
    DisableVoltage,
    /// xxxx_xxxx_0xxx_x01x
    QuickStop,
    /// xxxx_xxxx_1xxx_xxxx
    FaultReset,
}

impl Command {
    /// Decodes the command bits (0..3, 7) of a controlword.
    pub fn decode(cw: u16) -> Command {
        if cw & 0x80 != 0 {
            Command::FaultReset
        } else if cw & 0x02 == 0 {
            Command::DisableVoltage
        } else if cw & 0x06 == 0x02 {
            Command::QuickStop
        } else if cw & 0x07 == 0x06 {
            Command::Shutdown
        } else if cw & 0x0F == 0x07 {
            Command::SwitchOn
        } else {
            Command::EnableOperation
        }
    }
}

/// Host side: the controlword that moves a drive in `state` one step towards "Operation
/// enabled". `prev_cw` is the controlword sent last, so that a fault reset is a rising edge of
/// bit 7 (0x0000 is sent in between).
pub fn next_enable_controlword(state: State, prev_cw: u16) -> u16 {
    use controlword::*;
    match state {
        State::NotReadyToSwitchOn | State::FaultReactionActive => DISABLE_VOLTAGE,
        State::Fault if prev_cw & FAULT_RESET != 0 => DISABLE_VOLTAGE,
        State::Fault => FAULT_RESET,
        State::SwitchOnDisabled => SHUTDOWN,
        State::ReadyToSwitchOn => SWITCH_ON,
        State::SwitchedOn | State::OperationEnabled => ENABLE_OPERATION,
        // transition 12 first: leaving quick stop through "Switch on disabled" is the safe way
        State::QuickStopActive => DISABLE_VOLTAGE,
    }
}

/// Host side: the controlword that takes a drive in `state` out of torque production and to
/// "Switch on disabled": Quick stop from "Operation enabled", then Disable voltage.
pub fn disable_controlword(state: State) -> u16 {
    match state {
        State::OperationEnabled => controlword::QUICK_STOP,
        _ => controlword::DISABLE_VOLTAGE,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: [State; 8] = [
        State::NotReadyToSwitchOn,
        State::SwitchOnDisabled,
        State::ReadyToSwitchOn,
        State::SwitchedOn,
        State::OperationEnabled,
        State::QuickStopActive,
        State::FaultReactionActive,
        State::Fault,
    ];

    #[test]
    fn statusword_round_trips_and_known_values_decode() {
        for s in ALL {
            assert_eq!(State::from_statusword(s.statusword()), Some(s));
            // other bits (warning, target reached, manufacturer bits) do not change the state
            assert_eq!(State::from_statusword(s.statusword() | 0x8480), Some(s));
        }
        // values as typical drives report them
        assert_eq!(
            State::from_statusword(0x0250),
            Some(State::SwitchOnDisabled)
        );
        assert_eq!(State::from_statusword(0x0231), Some(State::ReadyToSwitchOn));
        assert_eq!(State::from_statusword(0x0233), Some(State::SwitchedOn));
        assert_eq!(
            State::from_statusword(0x0237),
            Some(State::OperationEnabled)
        );
        assert_eq!(
            State::from_statusword(0x1637),
            Some(State::OperationEnabled)
        );
        assert_eq!(State::from_statusword(0x0217), Some(State::QuickStopActive));
        assert_eq!(State::from_statusword(0x0218), Some(State::Fault));
        assert_eq!(
            State::from_statusword(0x021F),
            Some(State::FaultReactionActive)
        );
        // bit 6 set with ready bits: not a state
        assert_eq!(State::from_statusword(0x0061), None);
    }

    #[test]
    fn command_coding() {
        assert_eq!(Command::decode(0x0006), Command::Shutdown);
        assert_eq!(Command::decode(0x000E), Command::Shutdown);
        assert_eq!(Command::decode(0x0007), Command::SwitchOn);
        assert_eq!(Command::decode(0x000F), Command::EnableOperation);
        assert_eq!(Command::decode(0x0000), Command::DisableVoltage);
        assert_eq!(Command::decode(0x000D), Command::DisableVoltage);
        assert_eq!(Command::decode(0x0002), Command::QuickStop);
        assert_eq!(Command::decode(0x000B), Command::QuickStop);
        assert_eq!(Command::decode(0x0080), Command::FaultReset);
        assert_eq!(Command::decode(0x008F), Command::FaultReset);
    }

    /// Host and device halves together: from every state the host's controlwords reach
    /// Operation enabled within a few cycles.
    #[test]
    fn host_enables_device_from_every_state() {
        for start in ALL {
            let (mut s, mut cw) = (start, 0u16);
            let mut steps = 0;
            while s != State::OperationEnabled {
                let next = next_enable_controlword(s, cw);
                s = s.apply(next, cw);
                cw = next;
                steps += 1;
                assert!(steps <= 8, "stuck from {start:?} at {s:?}");
            }
        }
    }

    #[test]
    fn host_disables_device() {
        for start in ALL.into_iter().filter(|s| !s.is_fault()) {
            let (mut s, mut cw) = (start, controlword::ENABLE_OPERATION);
            for _ in 0..3 {
                let next = disable_controlword(s);
                s = s.apply(next, cw);
                cw = next;
            }
            assert_eq!(s, State::SwitchOnDisabled, "from {start:?}");
            assert!(!s.is_powered());
        }
        // enabled -> quick stop -> switch on disabled
        let s =
            State::OperationEnabled.apply(controlword::QUICK_STOP, controlword::ENABLE_OPERATION);
        assert_eq!(s, State::QuickStopActive);
        assert_eq!(
            s.apply(controlword::DISABLE_VOLTAGE, controlword::QUICK_STOP),
            State::SwitchOnDisabled
        );
    }

    #[test]
    fn fault_reset_needs_a_rising_edge() {
        assert_eq!(State::Fault.apply(0x0080, 0x0080), State::Fault);
        assert_eq!(State::Fault.apply(0x0080, 0x0000), State::SwitchOnDisabled);
        assert_eq!(State::Fault.apply(0x000F, 0x0000), State::Fault);
        // enable commands do nothing in fault; the host alternates 0x80 / 0x00
        assert_eq!(next_enable_controlword(State::Fault, 0x000F), 0x0080);
        assert_eq!(next_enable_controlword(State::Fault, 0x0080), 0x0000);
    }

    #[test]
    fn transitions_of_the_standard() {
        use controlword::*;
        let t = |s: State, cw| s.apply(cw, 0);
        assert_eq!(t(State::SwitchOnDisabled, SHUTDOWN), State::ReadyToSwitchOn); // 2
        assert_eq!(t(State::ReadyToSwitchOn, SWITCH_ON), State::SwitchedOn); // 3
        assert_eq!(
            t(State::SwitchedOn, ENABLE_OPERATION),
            State::OperationEnabled
        ); // 4
        assert_eq!(t(State::OperationEnabled, SWITCH_ON), State::SwitchedOn); // 5
        assert_eq!(t(State::SwitchedOn, SHUTDOWN), State::ReadyToSwitchOn); // 6
        assert_eq!(
            t(State::ReadyToSwitchOn, QUICK_STOP),
            State::SwitchOnDisabled
        ); // 7
        assert_eq!(t(State::OperationEnabled, SHUTDOWN), State::ReadyToSwitchOn); // 8
        assert_eq!(
            t(State::OperationEnabled, DISABLE_VOLTAGE),
            State::SwitchOnDisabled
        ); // 9
        assert_eq!(
            t(State::SwitchedOn, DISABLE_VOLTAGE),
            State::SwitchOnDisabled
        ); // 10
        assert_eq!(
            t(State::OperationEnabled, QUICK_STOP),
            State::QuickStopActive
        ); // 11
        assert_eq!(
            t(State::QuickStopActive, DISABLE_VOLTAGE),
            State::SwitchOnDisabled
        ); // 12
        assert_eq!(
            t(State::QuickStopActive, ENABLE_OPERATION),
            State::OperationEnabled
        ); // 16
           // not allowed: enable straight from switch on disabled
        assert_eq!(
            t(State::SwitchOnDisabled, ENABLE_OPERATION),
            State::SwitchOnDisabled
        );
    }
}
