//! libcomedi, loaded at run time (`dlopen("libcomedi.so.0")`).
//!
//! Why run-time loading and not a cargo feature or a link-time dependency: one microgripd binary
//! serves the simulated default, the emulated card and a real card; building it needs no Comedi
//! headers or library, and a lab installs `libcomedi0` (Debian) when it attaches a card, without
//! a rebuild. A missing library is a clear start-up error naming the package, never a
//! silent fallback to the simulation. The symbols are resolved once at start; per tick the cost
//! is one indirect call to `comedi_do_insnlist`, as with a linked library.

use crate::backend::OpenError;
use core::ffi::{c_char, c_int, c_uint, c_void};
use microgrip_comedi_abi::{
    AREF_GROUND, ComediInsn, ComediInsnlist, ComediPolynomial, ComediRange, INSN_READ, Lsampl,
    cr_pack,
};
use std::ffi::{CStr, CString};
use std::sync::OnceLock;

/// An opaque `comedi_t *`.
pub type Device = *mut c_void;
/// An opaque `comedi_calibration_t *`.
pub type Calibration = *mut c_void;

/// The library's functions used here, with the signatures of `comedilib.h` 0.11.
pub struct Comedilib {
    pub open: unsafe extern "C" fn(*const c_char) -> Device,
    pub close: unsafe extern "C" fn(Device) -> c_int,
    pub get_n_subdevices: unsafe extern "C" fn(Device) -> c_int,
    pub get_version_code: unsafe extern "C" fn(Device) -> c_int,
    pub get_driver_name: unsafe extern "C" fn(Device) -> *const c_char,
    pub get_board_name: unsafe extern "C" fn(Device) -> *const c_char,
    pub get_subdevice_type: unsafe extern "C" fn(Device, c_uint) -> c_int,
    pub get_subdevice_flags: unsafe extern "C" fn(Device, c_uint) -> c_int,
    pub get_n_channels: unsafe extern "C" fn(Device, c_uint) -> c_int,
    pub get_maxdata: unsafe extern "C" fn(Device, c_uint, c_uint) -> Lsampl,
    pub get_n_ranges: unsafe extern "C" fn(Device, c_uint, c_uint) -> c_int,
    pub get_range: unsafe extern "C" fn(Device, c_uint, c_uint, c_uint) -> *const ComediRange,
    pub do_insnlist: unsafe extern "C" fn(Device, *mut ComediInsnlist) -> c_int,
    pub do_insn: unsafe extern "C" fn(Device, *mut ComediInsn) -> c_int,
    pub lock: unsafe extern "C" fn(Device, c_uint) -> c_int,
    pub fileno: unsafe extern "C" fn(Device) -> c_int,
    pub unlock: unsafe extern "C" fn(Device, c_uint) -> c_int,
    pub errno: unsafe extern "C" fn() -> c_int,
    pub strerror: unsafe extern "C" fn(c_int) -> *const c_char,
    pub get_hardcal_converter: unsafe extern "C" fn(
        Device,
        c_uint,
        c_uint,
        c_uint,
        c_uint,
        *mut ComediPolynomial,
    ) -> c_int,
    pub get_softcal_converter: unsafe extern "C" fn(
        c_uint,
        c_uint,
        c_uint,
        c_uint,
        Calibration,
        *mut ComediPolynomial,
    ) -> c_int,
    pub parse_calibration_file: unsafe extern "C" fn(*const c_char) -> Calibration,
    pub cleanup_calibration: unsafe extern "C" fn(Calibration),
    pub get_default_calibration_path: unsafe extern "C" fn(Device) -> *mut c_char,
    pub to_physical: unsafe extern "C" fn(Lsampl, *const ComediPolynomial) -> f64,
    pub from_physical: unsafe extern "C" fn(f64, *const ComediPolynomial) -> Lsampl,
}

/// The shared object name (Debian package `libcomedi0`).
pub const LIBRARY: &str = "libcomedi.so.0";

fn dl_error() -> String {
    // SAFETY: dlerror returns NULL or a NUL-terminated string owned by libdl, valid until the
    // next dl* call on this thread; we copy it at once.
    let p = unsafe { libc::dlerror() };
    if p.is_null() {
        "unknown error".into()
    } else {
        // SAFETY: as above, p is a valid C string.
        unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
    }
}

impl Comedilib {
    /// Loads the library once per process.
    pub fn get() -> Result<&'static Comedilib, OpenError> {
        static LIB: OnceLock<Result<Comedilib, String>> = OnceLock::new();
        LIB.get_or_init(Comedilib::load)
            .as_ref()
            .map_err(|reason| OpenError::Library {
                library: LIBRARY.into(),
                reason: reason.clone(),
            })
    }

    // Each symbol's type is its struct field's, inferred at the transmute; spelling the 25
    // signatures twice would only add places to get one wrong.
    #[allow(clippy::missing_transmute_annotations)]
    fn load() -> Result<Comedilib, String> {
        let name = CString::new(LIBRARY).expect("no NUL");
        // SAFETY: dlopen with a valid C string; the handle is never closed (the library stays
        // loaded for the process's life, so the function pointers below stay valid).
        let h = unsafe { libc::dlopen(name.as_ptr(), libc::RTLD_NOW | libc::RTLD_LOCAL) };
        if h.is_null() {
            return Err(format!(
                "{} (install Debian's libcomedi0, or use the simulated backend)",
                dl_error()
            ));
        }
        macro_rules! sym {
            ($name:literal) => {{
                let c = CString::new($name).expect("no NUL");
                // SAFETY: dlsym on a live handle with a valid C string.
                let p = unsafe { libc::dlsym(h, c.as_ptr()) };
                if p.is_null() {
                    return Err(format!("{}: no symbol {}: {}", LIBRARY, $name, dl_error()));
                }
                // SAFETY: the symbol is the comedilib 0.11 function of that name, whose C
                // signature is the field's type (comedilib.h); a data pointer and a function
                // pointer have the same size on the supported platforms.
                unsafe { core::mem::transmute::<*mut c_void, _>(p) }
            }};
        }
        Ok(Comedilib {
            open: sym!("comedi_open"),
            close: sym!("comedi_close"),
            get_n_subdevices: sym!("comedi_get_n_subdevices"),
            get_version_code: sym!("comedi_get_version_code"),
            get_driver_name: sym!("comedi_get_driver_name"),
            get_board_name: sym!("comedi_get_board_name"),
            get_subdevice_type: sym!("comedi_get_subdevice_type"),
            get_subdevice_flags: sym!("comedi_get_subdevice_flags"),
            get_n_channels: sym!("comedi_get_n_channels"),
            get_maxdata: sym!("comedi_get_maxdata"),
            get_n_ranges: sym!("comedi_get_n_ranges"),
            get_range: sym!("comedi_get_range"),
            do_insnlist: sym!("comedi_do_insnlist"),
            do_insn: sym!("comedi_do_insn"),
            lock: sym!("comedi_lock"),
            fileno: sym!("comedi_fileno"),
            unlock: sym!("comedi_unlock"),
            errno: sym!("comedi_errno"),
            strerror: sym!("comedi_strerror"),
            get_hardcal_converter: sym!("comedi_get_hardcal_converter"),
            get_softcal_converter: sym!("comedi_get_softcal_converter"),
            parse_calibration_file: sym!("comedi_parse_calibration_file"),
            cleanup_calibration: sym!("comedi_cleanup_calibration"),
            get_default_calibration_path: sym!("comedi_get_default_calibration_path"),
            to_physical: sym!("comedi_to_physical"),
            from_physical: sym!("comedi_from_physical"),
        })
    }

    /// The library's last error code (an errno, or one of comedilib's own codes).
    pub fn last_errno(&self) -> i32 {
        // SAFETY: comedi_errno takes no argument and reads the library's thread-local error.
        unsafe { (self.errno)() }
    }

    /// The library's text for an error code.
    pub fn error_text(&self, code: i32) -> String {
        // SAFETY: comedi_strerror returns a pointer to a static NUL-terminated string.
        let p = unsafe { (self.strerror)(code) };
        if p.is_null() {
            format!("error {code}")
        } else {
            // SAFETY: as above.
            unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
        }
    }
}

/// A C string from libcomedi (NULL becomes empty).
fn c_text(p: *const c_char) -> String {
    if p.is_null() {
        String::new()
    } else {
        // SAFETY: libcomedi's name getters return NUL-terminated strings owned by the device.
        unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
    }
}

/// An open `comedi_t` with its library: the only way the rest of the backend reaches a
/// device, so no public function takes a raw pointer.
#[derive(Clone, Copy)]
pub struct Handle<'a> {
    pub lib: &'a Comedilib,
    dev: Device,
}

impl<'a> Handle<'a> {
    /// # Safety
    /// `dev` is an open device of `lib`, valid for as long as the handle is used.
    pub unsafe fn new(lib: &'a Comedilib, dev: Device) -> Self {
        Handle { lib, dev }
    }

    pub fn raw(&self) -> Device {
        self.dev
    }

    /// The device's file descriptor (owned by libcomedi; closed with the device).
    pub fn fd(&self) -> c_int {
        // SAFETY: `dev` is open (the constructor's contract); comedi_fileno only reads.
        unsafe { (self.lib.fileno)(self.dev) }
    }

    /// One reading of `chan` on `s` by an instruction (range 0, ground): the raw code.
    pub fn read_code(&self, s: u32, chan: u32) -> Result<Lsampl, i32> {
        let mut data: Lsampl = 0;
        let mut insn = ComediInsn {
            insn: INSN_READ,
            n: 1,
            data: &mut data,
            subdev: s,
            chanspec: cr_pack(chan, 0, AREF_GROUND),
            unused: [0; 3],
        };
        // SAFETY: `dev` is open; the instruction's data pointer is to a live local of one
        // sample, as n says.
        let r = unsafe { (self.lib.do_insn)(self.dev, &mut insn) };
        if r < 0 {
            Err(self.lib.last_errno())
        } else {
            Ok(data)
        }
    }

    pub fn n_subdevices(&self) -> i32 {
        // SAFETY: `dev` is open (the constructor's contract); the getter only reads.
        unsafe { (self.lib.get_n_subdevices)(self.dev) }
    }

    /// (type, flags, channels, maxdata of channel 0) of a subdevice; -1 fields when invalid.
    pub fn subdevice(&self, s: u32) -> (i32, i32, i32, u32) {
        // SAFETY: as above; out-of-range indices return -1.
        unsafe {
            (
                (self.lib.get_subdevice_type)(self.dev, s),
                (self.lib.get_subdevice_flags)(self.dev, s),
                (self.lib.get_n_channels)(self.dev, s),
                (self.lib.get_maxdata)(self.dev, s, 0),
            )
        }
    }

    pub fn maxdata(&self, s: u32, chan: u32) -> u32 {
        // SAFETY: as above.
        unsafe { (self.lib.get_maxdata)(self.dev, s, chan) }
    }

    /// The ranges of one channel.
    pub fn ranges(&self, s: u32, chan: u32) -> Vec<ComediRange> {
        // SAFETY: as above.
        let n = unsafe { (self.lib.get_n_ranges)(self.dev, s, chan) };
        (0..n.max(0) as u32)
            .filter_map(|r| {
                // SAFETY: as above; the pointer, when not NULL, points into the device's
                // table, valid while the device is open; the value is copied at once.
                let p = unsafe { (self.lib.get_range)(self.dev, s, chan, r) };
                // SAFETY: p is NULL or a valid comedi_range.
                (!p.is_null()).then(|| unsafe { *p })
            })
            .collect()
    }

    pub fn driver_name(&self) -> String {
        // SAFETY: returns a string owned by the open device.
        c_text(unsafe { (self.lib.get_driver_name)(self.dev) })
    }

    pub fn board_name(&self) -> String {
        // SAFETY: as above.
        c_text(unsafe { (self.lib.get_board_name)(self.dev) })
    }

    pub fn version_code(&self) -> u32 {
        // SAFETY: as above.
        unsafe { (self.lib.get_version_code)(self.dev) }.max(0) as u32
    }

    /// Where `comedi_soft_calibrate` writes this board's calibration.
    pub fn default_calibration_path(&self) -> String {
        // SAFETY: returns a malloc'd NUL-terminated path (or NULL), which we copy and free.
        let p = unsafe { (self.lib.get_default_calibration_path)(self.dev) };
        let path = c_text(p);
        // SAFETY: p came from malloc inside libcomedi (or is NULL; free(NULL) is a no-op).
        unsafe { libc::free(p.cast()) };
        path
    }
}
