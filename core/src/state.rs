//! The regulator's dynamic state as plain `Copy` data, and its byte format.
//!
//! The state is what an FMU's `fmi2GetFMUstate` saves and a replay restores: the integral
//! `∫ lambda s(dq) dt`, the filter state `qc`, and the sample counter. The byte format is
//! little-endian with a magic and a version tag and no pointers, so it survives a process:
//!
//! ```text
//! "OFPS" | version u16 | N u16 | samples u64 | initialised u8 | integral[N] f64 | qc[N] f64
//! ```

use crate::error::StateError;
use crate::Vector;

/// Format version written by [`RegulatorState::write_bytes`].
pub const STATE_VERSION: u16 = 1;
const MAGIC: &[u8; 4] = b"OFPS";
const HEADER: usize = 4 + 2 + 2 + 8 + 1;

/// Dynamic state of an `N`-joint regulator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegulatorState<const N: usize> {
    /// `∫_0^t lambda s(dq) dt` per joint (rad s).
    pub integral: Vector<N>,
    /// Filter state `qc` of eq. (12) (rad/s).
    pub qc: Vector<N>,
    /// Samples taken since the start.
    pub samples: u64,
    /// Whether the first measurement has fixed `qc(0)`.
    pub initialised: bool,
}

impl<const N: usize> Default for RegulatorState<N> {
    fn default() -> Self {
        Self {
            integral: Vector::zeros(),
            qc: Vector::zeros(),
            samples: 0,
            initialised: false,
        }
    }
}

impl<const N: usize> RegulatorState<N> {
    /// Length of the byte form.
    pub const BYTES: usize = HEADER + 16 * N;

    /// Writes the byte form into `buf` and returns its length.
    pub fn write_bytes(&self, buf: &mut [u8]) -> Result<usize, StateError> {
        if buf.len() < Self::BYTES {
            return Err(StateError::TooShort {
                need: Self::BYTES,
                got: buf.len(),
            });
        }
        buf[0..4].copy_from_slice(MAGIC);
        buf[4..6].copy_from_slice(&STATE_VERSION.to_le_bytes());
        buf[6..8].copy_from_slice(&(N as u16).to_le_bytes());
        buf[8..16].copy_from_slice(&self.samples.to_le_bytes());
        buf[16] = self.initialised as u8;
        let mut at = HEADER;
        for x in self.integral.iter().chain(self.qc.iter()) {
            buf[at..at + 8].copy_from_slice(&x.to_le_bytes());
            at += 8;
        }
        Ok(at)
    }

    /// Reads a state written by [`Self::write_bytes`], checking magic, version, joints and values.
    pub fn read_bytes(buf: &[u8]) -> Result<Self, StateError> {
        if buf.len() < HEADER {
            return Err(StateError::TooShort {
                need: Self::BYTES,
                got: buf.len(),
            });
        }
        if &buf[0..4] != MAGIC {
            return Err(StateError::BadMagic);
        }
        let version = u16::from_le_bytes([buf[4], buf[5]]);
        if version != STATE_VERSION {
            return Err(StateError::Version(version));
        }
        let n = u16::from_le_bytes([buf[6], buf[7]]) as usize;
        if n != N {
            return Err(StateError::Joints {
                expected: N,
                found: n,
            });
        }
        if buf.len() < Self::BYTES {
            return Err(StateError::TooShort {
                need: Self::BYTES,
                got: buf.len(),
            });
        }
        let mut word = [0u8; 8];
        word.copy_from_slice(&buf[8..16]);
        let samples = u64::from_le_bytes(word);
        let initialised = match buf[16] {
            0 => false,
            1 => true,
            _ => return Err(StateError::BadMagic),
        };
        let f = |i: usize| {
            let at = HEADER + 8 * i;
            let mut w = [0u8; 8];
            w.copy_from_slice(&buf[at..at + 8]);
            f64::from_le_bytes(w)
        };
        let integral = Vector::<N>::from_fn(|j, _| f(j));
        let qc = Vector::<N>::from_fn(|j, _| f(N + j));
        let s = Self {
            integral,
            qc,
            samples,
            initialised,
        };
        s.check()?;
        Ok(s)
    }

    /// The byte form in a new vector.
    #[cfg(feature = "std")]
    pub fn to_bytes(&self) -> std::vec::Vec<u8> {
        let mut v = std::vec![0u8; Self::BYTES];
        self.write_bytes(&mut v).expect("buffer has BYTES length");
        v
    }

    pub(crate) fn check(&self) -> Result<(), StateError> {
        if self
            .integral
            .iter()
            .chain(self.qc.iter())
            .all(|x| x.is_finite())
        {
            Ok(())
        } else {
            Err(StateError::NonFinite)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> RegulatorState<3> {
        RegulatorState {
            integral: Vector::<3>::new(0.1, -2.5, 1e-300),
            qc: Vector::<3>::new(-39.0, 0.0, 7.25),
            samples: 123_456_789_012,
            initialised: true,
        }
    }

    #[test]
    fn bytes_round_trip() {
        let s = sample();
        let mut buf = [0u8; RegulatorState::<3>::BYTES];
        assert_eq!(s.write_bytes(&mut buf).unwrap(), RegulatorState::<3>::BYTES);
        assert_eq!(&buf[0..6], b"OFPS\x01\x00");
        assert_eq!(RegulatorState::<3>::read_bytes(&buf).unwrap(), s);
    }

    #[test]
    fn refuses_foreign_bytes() {
        let s = sample();
        let buf = s.to_bytes();
        assert_eq!(
            RegulatorState::<2>::read_bytes(&buf).unwrap_err(),
            StateError::Joints {
                expected: 2,
                found: 3
            }
        );
        assert!(matches!(
            RegulatorState::<3>::read_bytes(&buf[..20]),
            Err(StateError::TooShort { .. })
        ));
        let mut bad = buf.clone();
        bad[0] = b'X';
        assert_eq!(
            RegulatorState::<3>::read_bytes(&bad).unwrap_err(),
            StateError::BadMagic
        );
        let mut bad = buf.clone();
        bad[4] = 9;
        assert_eq!(
            RegulatorState::<3>::read_bytes(&bad).unwrap_err(),
            StateError::Version(9)
        );
        let mut bad = buf.clone();
        bad[17..25].copy_from_slice(&f64::NAN.to_le_bytes());
        assert_eq!(
            RegulatorState::<3>::read_bytes(&bad).unwrap_err(),
            StateError::NonFinite
        );
        let mut small = [0u8; 4];
        assert!(s.write_bytes(&mut small).is_err());
    }
}
