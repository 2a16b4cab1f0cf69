//! FMU states: `fmi2Get`/`Set`/`FreeFMUstate`, `fmi2SerializedFMUstateSize`,
//! `fmi2SerializeFMUstate`, `fmi2DeSerializeFMUstate`, and the byte format of a state.

use super::*;
use crate::bytes::BytesError;
use crate::model::ModelError;

pub(super) struct SavedState {
    cookie: u64,
    bytes: Vec<u8>,
}

impl<M: Model> Instance<M> {
    /// Serialises the full instance state (see the module docs).
    fn encode_state(&self) -> Result<Vec<u8>, ModelError> {
        let mut model = Vec::new();
        let mut w = Writer::new(&mut model);
        for v in &self.table {
            v.save(&self.model, &mut w)?;
        }
        self.model.write_internal(&mut w);
        let mut out = Vec::with_capacity(model.len() + 64);
        out.extend_from_slice(STATE_MAGIC);
        Writer::new(&mut out)
            .u16(STATE_FORMAT_VERSION)
            .block(self.guid.as_bytes())
            .u8(self.state as u8)
            .f64(self.time)
            .f64(self.start_time)
            .block(&model);
        Ok(out)
    }

    /// Checks and decodes bytes of [`Self::encode_state`] without changing anything.
    fn decode_state(&self, bytes: &[u8]) -> Result<(State, f64, f64, M), String> {
        let s = |e: BytesError| e.to_string();
        let mut r = Reader::new(bytes);
        if r.take(8).ok() != Some(&STATE_MAGIC[..]) {
            return Err("not an ofpid FMU state (bad magic)".into());
        }
        let version = r.u16().map_err(s)?;
        if version != STATE_FORMAT_VERSION {
            return Err(format!("unsupported FMU state format version {version} (this FMU reads {STATE_FORMAT_VERSION})"));
        }
        let guid = r.block().map_err(s)?;
        if guid != self.guid.as_bytes() {
            return Err(format!(
                "FMU state belongs to another model: GUID '{}', this FMU is '{}'",
                String::from_utf8_lossy(guid),
                self.guid
            ));
        }
        let state =
            State::from_u8(r.u8().map_err(s)?).ok_or("bad machine state byte in FMU state")?;
        if state == State::Fatal {
            return Err("FMU state was saved in the fatal state".into());
        }
        let time = r.f64("time").map_err(s)?;
        let start = r.f64("start time").map_err(s)?;
        let model = self.decode_model(r.block().map_err(s)?);
        r.finish().map_err(s)?;
        let model = model.map_err(|e| e.to_string())?;
        Ok((state, time, start, model))
    }

    /// The model block: the table's inputs and parameters in order (through their setters),
    /// then the model's internal state.
    fn decode_model(&self, bytes: &[u8]) -> Result<M, ModelError> {
        let mut r = Reader::new(bytes);
        let mut m = M::new();
        for v in &self.table {
            v.load(&mut m, &mut r)?;
        }
        m.read_internal(&mut r)?;
        r.finish()?;
        Ok(m)
    }

    fn tracked(&self, s: fmi2FMUstate) -> Result<*mut SavedState, Fail> {
        let p = s as *mut SavedState;
        if p.is_null() {
            return refused("FMUstate is a null pointer");
        }
        if !self.saved.contains(&p) {
            return refused("FMUstate was not created by this instance or was already freed");
        }
        Ok(p)
    }
}

/// `fmi2GetFMUstate`: a new state, or an update of `*state` if it is one of this instance's.
///
/// # Safety
/// `state` must be null or point to a writable `fmi2FMUstate`.
pub unsafe fn get_fmu_state<M: Model>(c: fmi2Component, state: *mut fmi2FMUstate) -> fmi2Status {
    let f = Function::GetFMUstate;
    unsafe {
        entry::<M>(c, f, |inst| {
            if state.is_null() {
                return refused(format!(
                    "{}: argument FMUstate is a null pointer",
                    f.c_name()
                ));
            }
            let bytes = inst
                .encode_state()
                .map_err(|e| Fail::Refused(format!("{}: {e}", f.c_name())))?;
            let existing = *state as *mut SavedState;
            if !existing.is_null() && inst.saved.contains(&existing) {
                (*existing).bytes = bytes;
            } else {
                let p = Box::into_raw(Box::new(SavedState {
                    cookie: COOKIE,
                    bytes,
                }));
                inst.saved.push(p);
                *state = p as fmi2FMUstate;
            }
            Ok(())
        })
    }
}

/// `fmi2SetFMUstate`: restores time, machine state and model.
///
/// # Safety
/// `state` must be null or a state of this instance.
pub unsafe fn set_fmu_state<M: Model>(c: fmi2Component, state: fmi2FMUstate) -> fmi2Status {
    let f = Function::SetFMUstate;
    unsafe {
        entry::<M>(c, f, |inst| {
            let p = inst.tracked(state).map_err(|e| prefix(f, e))?;
            if (*p).cookie != COOKIE {
                return refused(format!("{}: FMUstate is corrupted", f.c_name()));
            }
            let (st, time, start, model) = inst
                .decode_state(&(*p).bytes)
                .map_err(|e| Fail::Refused(format!("{}: {e}", f.c_name())))?;
            inst.state = st;
            inst.time = time;
            inst.start_time = start;
            inst.model = model;
            Ok(())
        })
    }
}

fn prefix(f: Function, e: Fail) -> Fail {
    match e {
        Fail::Refused(m) => Fail::Refused(format!("{}: {m}", f.c_name())),
        other => other,
    }
}

/// `fmi2FreeFMUstate`: frees `*state` and sets it to null.
///
/// # Safety
/// `state` must be null or point to a state pointer of this instance.
pub unsafe fn free_fmu_state<M: Model>(c: fmi2Component, state: *mut fmi2FMUstate) -> fmi2Status {
    let f = Function::FreeFMUstate;
    unsafe {
        entry::<M>(c, f, |inst| {
            if state.is_null() {
                return refused(format!(
                    "{}: argument FMUstate is a null pointer",
                    f.c_name()
                ));
            }
            if (*state).is_null() {
                return Ok(()); // freeing nothing is allowed
            }
            let p = inst.tracked(*state).map_err(|e| prefix(f, e))?;
            inst.saved.retain(|&s| s != p);
            drop(Box::from_raw(p));
            *state = std::ptr::null_mut();
            Ok(())
        })
    }
}

/// `fmi2SerializedFMUstateSize` (bytes).
///
/// # Safety
/// `size` must be null or writable.
pub unsafe fn serialized_fmu_state_size<M: Model>(
    c: fmi2Component,
    state: fmi2FMUstate,
    size: *mut usize,
) -> fmi2Status {
    let f = Function::SerializedFMUstateSize;
    unsafe {
        entry::<M>(c, f, |inst| {
            let p = inst.tracked(state).map_err(|e| prefix(f, e))?;
            if size.is_null() {
                return refused(format!("{}: argument size is a null pointer", f.c_name()));
            }
            *size = (*p).bytes.len();
            Ok(())
        })
    }
}

/// `fmi2SerializeFMUstate`: copies the state's bytes into `buf` of `size` bytes.
///
/// # Safety
/// `buf` must point to `size` writable bytes.
pub unsafe fn serialize_fmu_state<M: Model>(
    c: fmi2Component,
    state: fmi2FMUstate,
    buf: *mut fmi2Byte,
    size: usize,
) -> fmi2Status {
    let f = Function::SerializeFMUstate;
    unsafe {
        entry::<M>(c, f, |inst| {
            let p = inst.tracked(state).map_err(|e| prefix(f, e))?;
            let bytes = &(*p).bytes;
            if size < bytes.len() {
                return refused(format!(
                    "{}: buffer of {size} bytes is too small, need {}",
                    f.c_name(),
                    bytes.len()
                ));
            }
            let out = slice_mut(buf as *mut u8, size, f, "serializedState")?;
            out[..bytes.len()].copy_from_slice(bytes);
            Ok(())
        })
    }
}

/// `fmi2DeSerializeFMUstate`: checks the bytes completely (magic, version, GUID, values) and
/// makes a state of this instance of them; bad bytes are refused and `*state` is untouched.
///
/// # Safety
/// `buf` must point to `size` readable bytes; `state` must be null or writable.
pub unsafe fn deserialize_fmu_state<M: Model>(
    c: fmi2Component,
    buf: *const fmi2Byte,
    size: usize,
    state: *mut fmi2FMUstate,
) -> fmi2Status {
    let f = Function::DeSerializeFMUstate;
    unsafe {
        entry::<M>(c, f, |inst| {
            if state.is_null() {
                return refused(format!(
                    "{}: argument FMUstate is a null pointer",
                    f.c_name()
                ));
            }
            if buf.is_null() {
                return refused(format!(
                    "{}: argument serializedState is a null pointer",
                    f.c_name()
                ));
            }
            let bytes = slice(buf as *const u8, size, f, "serializedState")?;
            inst.decode_state(bytes)
                .map_err(|e| Fail::Refused(format!("{}: {e}", f.c_name())))?;
            let existing = *state as *mut SavedState;
            if !existing.is_null() && inst.saved.contains(&existing) {
                (*existing).bytes = bytes.to_vec();
            } else {
                let p = Box::into_raw(Box::new(SavedState {
                    cookie: COOKIE,
                    bytes: bytes.to_vec(),
                }));
                inst.saved.push(p);
                *state = p as fmi2FMUstate;
            }
            Ok(())
        })
    }
}
