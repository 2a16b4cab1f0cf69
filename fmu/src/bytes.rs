//! Little-endian byte writer and reader for FMU states: plain data, no pointers, so a state
//! serialised in one process restores in another.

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
    pub fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        if self.buf.len() - self.at < n {
            return Err(format!(
                "state truncated: need {n} bytes at offset {}, have {}",
                self.at,
                self.buf.len() - self.at
            ));
        }
        let s = &self.buf[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }

    fn arr<const K: usize>(&mut self) -> Result<[u8; K], String> {
        let mut a = [0u8; K];
        a.copy_from_slice(self.take(K)?);
        Ok(a)
    }

    /// One byte.
    pub fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    /// A 16-bit value.
    pub fn u16(&mut self) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.arr()?))
    }
    /// A 32-bit value.
    pub fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.arr()?))
    }
    /// A 64-bit value.
    pub fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.arr()?))
    }
    /// A finite float; `what` names it in the error.
    pub fn f64(&mut self, what: &str) -> Result<f64, String> {
        let v = f64::from_le_bytes(self.arr()?);
        if v.is_finite() {
            Ok(v)
        } else {
            Err(format!("state value {what} is not finite"))
        }
    }
    /// `out.len()` finite floats.
    pub fn f64s(&mut self, what: &str, out: &mut [f64]) -> Result<(), String> {
        for (i, x) in out.iter_mut().enumerate() {
            *x = self.f64(&format!("{what}[{}]", i + 1))?;
        }
        Ok(())
    }
    /// A boolean byte (0 or 1).
    pub fn bool(&mut self, what: &str) -> Result<bool, String> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(format!("state value {what} is {b}, not a boolean")),
        }
    }
    /// A length-prefixed block written by [`Writer::block`].
    pub fn block(&mut self) -> Result<&'a [u8], String> {
        let n = self.u32()? as usize;
        self.take(n)
    }
    /// Fails unless every byte was read.
    pub fn finish(&self) -> Result<(), String> {
        if self.at == self.buf.len() {
            Ok(())
        } else {
            Err(format!(
                "state has {} unexpected trailing bytes",
                self.buf.len() - self.at
            ))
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
        assert!(r.u8().unwrap_err().contains("truncated"));
        let mut w = Vec::new();
        Writer::new(&mut w).f64(f64::NAN).u8(2);
        let mut r = Reader::new(&w);
        assert!(r.f64("q[1]").unwrap_err().contains("q[1]"));
        assert!(r.bool("flag").unwrap_err().contains("flag"));
    }
}
