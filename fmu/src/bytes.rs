//! Little-endian byte writer and reader for FMU states: plain data, no pointers, so a state
//! serialised in one process restores in another.

/// FNV-1a, 64 bits: the checksum that closes an FMU state. Each byte step (xor, then multiply
/// by an odd number) is a bijection of the hash, so any change confined to one byte (every
/// single-bit flip) changes it; other corruption goes unseen with probability about 2^-64.
/// It is no protection against a deliberate forgery.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Appends little-endian values to a byte vector.
#[derive(Debug)]
pub struct Writer<'a> {
    out: &'a mut Vec<u8>,
}

impl<'a> Writer<'a> {
    /// A writer appending to `out`.
    pub fn new(out: &'a mut Vec<u8>) -> Self {
        Self { out }
    }

    fn buf(&mut self) -> &mut Vec<u8> {
        self.out
    }

    /// One byte.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf().push(v);
        self
    }
    /// A 16-bit value.
    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.buf().extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A 32-bit value.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.buf().extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A 64-bit value.
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.buf().extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A 128-bit value.
    pub fn u128(&mut self, v: u128) -> &mut Self {
        self.buf().extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A float.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.buf().extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Several floats.
    pub fn f64s(&mut self, v: &[f64]) -> &mut Self {
        for x in v {
            self.f64(*x);
        }
        self
    }
    /// A boolean as one byte.
    pub fn bool(&mut self, v: bool) -> &mut Self {
        self.u8(v as u8)
    }
    /// Raw bytes, prefixed by their length as u32.
    pub fn block(&mut self, v: &[u8]) -> &mut Self {
        self.u32(v.len() as u32);
        self.buf().extend_from_slice(v);
        self
    }
}

/// Why bytes of an FMU state cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BytesError {
    /// Fewer bytes are left than a value needs.
    #[error("state truncated: need {need} bytes at offset {at}, have {have}")]
    Truncated {
        /// Bytes needed.
        need: usize,
        /// Offset of the read.
        at: usize,
        /// Bytes left.
        have: usize,
    },
    /// A float is NaN or infinite.
    #[error("state value {0} is not finite")]
    NotFinite(String),
    /// A boolean byte is neither 0 nor 1.
    #[error("state value {what} is {byte}, not a boolean")]
    NotBool {
        /// The value's name.
        what: String,
        /// The byte found.
        byte: u8,
    },
    /// Bytes are left after the last value.
    #[error("state has {0} unexpected trailing bytes")]
    Trailing(usize),
}

/// Reads little-endian values; every read names the byte offset on failure.
#[derive(Debug)]
pub struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    /// A reader over `buf`.
    pub fn new(buf: &'a [u8]) -> Self {
        Self { buf, at: 0 }
    }

    /// `n` raw bytes.
    pub fn take(&mut self, n: usize) -> Result<&'a [u8], BytesError> {
        if self.buf.len() - self.at < n {
            return Err(BytesError::Truncated {
                need: n,
                at: self.at,
                have: self.buf.len() - self.at,
            });
        }
        let s = &self.buf[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }

    fn arr<const K: usize>(&mut self) -> Result<[u8; K], BytesError> {
        let mut a = [0u8; K];
        a.copy_from_slice(self.take(K)?);
        Ok(a)
    }

    /// One byte.
    pub fn u8(&mut self) -> Result<u8, BytesError> {
        Ok(self.take(1)?[0])
    }
    /// A 16-bit value.
    pub fn u16(&mut self) -> Result<u16, BytesError> {
        Ok(u16::from_le_bytes(self.arr()?))
    }
    /// A 32-bit value.
    pub fn u32(&mut self) -> Result<u32, BytesError> {
        Ok(u32::from_le_bytes(self.arr()?))
    }
    /// A 64-bit value.
    pub fn u64(&mut self) -> Result<u64, BytesError> {
        Ok(u64::from_le_bytes(self.arr()?))
    }
    /// A 128-bit value.
    pub fn u128(&mut self) -> Result<u128, BytesError> {
        Ok(u128::from_le_bytes(self.arr()?))
    }
    /// A finite float; `what` names it in the error.
    pub fn f64(&mut self, what: &str) -> Result<f64, BytesError> {
        let v = f64::from_le_bytes(self.arr()?);
        if v.is_finite() {
            Ok(v)
        } else {
            Err(BytesError::NotFinite(what.to_string()))
        }
    }
    /// `out.len()` finite floats.
    pub fn f64s(&mut self, what: &str, out: &mut [f64]) -> Result<(), BytesError> {
        for (i, x) in out.iter_mut().enumerate() {
            *x = self.f64(&format!("{what}[{}]", i + 1))?;
        }
        Ok(())
    }
    /// A boolean byte (0 or 1).
    pub fn bool(&mut self, what: &str) -> Result<bool, BytesError> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            byte => Err(BytesError::NotBool {
                what: what.to_string(),
                byte,
            }),
        }
    }
    /// A length-prefixed block written by [`Writer::block`].
    pub fn block(&mut self) -> Result<&'a [u8], BytesError> {
        let n = self.u32()? as usize;
        self.take(n)
    }
    /// Fails unless every byte was read.
    pub fn finish(&self) -> Result<(), BytesError> {
        if self.at == self.buf.len() {
            Ok(())
        } else {
            Err(BytesError::Trailing(self.buf.len() - self.at))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_refusals() {
        let mut v = Vec::new();
        Writer::new(&mut v)
            .u8(7)
            .u16(300)
            .u32(70000)
            .u64(1 << 40)
            .f64(-1.5)
            .bool(true)
            .block(b"abc");
        let mut r = Reader::new(&v);
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.u16().unwrap(), 300);
        assert_eq!(r.u32().unwrap(), 70000);
        assert_eq!(r.u64().unwrap(), 1 << 40);
        assert_eq!(r.f64("x").unwrap(), -1.5);
        assert!(r.bool("b").unwrap());
        assert_eq!(r.block().unwrap(), b"abc");
        r.finish().unwrap();
        assert!(r.u8().unwrap_err().to_string().contains("truncated"));
        let mut w = Vec::new();
        Writer::new(&mut w).f64(f64::NAN).u8(2);
        let mut r = Reader::new(&w);
        assert!(r.f64("q[1]").unwrap_err().to_string().contains("q[1]"));
        assert!(r.bool("flag").unwrap_err().to_string().contains("flag"));
    }
}
