//! The Rust mirror of comedi.h (`src/lib.rs`) against the real header: a C program
//! compiled with the system's `comedi.h`/`comedilib.h` (Debian's libcomedi-dev, which
//! `.ci/setup` installs) prints every size, offset, ioctl number and constant, and they must be
//! ours. An independent reference: the header is the one libcomedi and the kernel are built from.

use core::mem::{offset_of, size_of};
use microgrip_comedi_abi::*;
use std::collections::HashMap;
use std::process::Command;

const PROGRAM: &str = r#"
#include <stdio.h>
#include <stddef.h>
#include <comedilib.h>
#define S(t) printf(#t " %zu\n", sizeof(t));
#define O(t, f) printf(#t "." #f " %zu\n", offsetof(t, f));
#define V(n) printf(#n " %lu\n", (unsigned long)(n));
int main(void) {
  S(comedi_devinfo) O(comedi_devinfo, n_subdevs) O(comedi_devinfo, driver_name)
  O(comedi_devinfo, board_name) O(comedi_devinfo, read_subdevice) O(comedi_devinfo, write_subdevice)
  S(comedi_subdinfo) O(comedi_subdinfo, n_chan) O(comedi_subdinfo, subd_flags) O(comedi_subdinfo, maxdata)
  O(comedi_subdinfo, range_type) O(comedi_subdinfo, settling_time_0) O(comedi_subdinfo, insn_bits_support)
  S(comedi_chaninfo) O(comedi_chaninfo, maxdata_list) O(comedi_chaninfo, flaglist) O(comedi_chaninfo, rangelist)
  S(comedi_rangeinfo) O(comedi_rangeinfo, range_ptr)
  S(comedi_krange) O(comedi_krange, max) O(comedi_krange, flags)
  S(comedi_insn) O(comedi_insn, n) O(comedi_insn, data) O(comedi_insn, subdev) O(comedi_insn, chanspec)
  S(comedi_insnlist) O(comedi_insnlist, insns)
  S(comedi_range) O(comedi_range, max) O(comedi_range, unit)
  S(comedi_polynomial_t) O(comedi_polynomial_t, expansion_origin) O(comedi_polynomial_t, order)
  V(COMEDI_DEVINFO) V(COMEDI_SUBDINFO) V(COMEDI_CHANINFO) V(COMEDI_RANGEINFO) V(COMEDI_INSNLIST)
  V(COMEDI_INSN) V(COMEDI_LOCK) V(COMEDI_UNLOCK) V(COMEDI_CANCEL) V(COMEDI_POLL)
  V(INSN_READ) V(INSN_WRITE) V(INSN_BITS) V(INSN_CONFIG) V(INSN_GTOD)
  V(SDF_SOFT_CALIBRATED) V(SDF_READABLE) V(SDF_WRITABLE) V(SDF_GROUND) V(SDF_DIFF) V(SDF_CMD)
  V(COMEDI_SUBD_AI) V(COMEDI_SUBD_AO) V(COMEDI_SUBD_DIO) V(COMEDI_SUBD_CALIB) V(COMEDI_SUBD_MEMORY)
  V(AREF_GROUND) V(AREF_DIFF) V(RF_EXTERNAL) V(CR_PACK(5, 3, 2)) V(COMEDI_NAMELEN)
  V(COMEDI_TO_PHYSICAL) V(COMEDI_FROM_PHYSICAL)
  return 0;
}
"#;

fn c_values() -> HashMap<String, usize> {
    let dir = std::env::temp_dir().join(format!("comedi-abi-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let src = dir.join("abi.c");
    let exe = dir.join("abi");
    std::fs::write(&src, PROGRAM).unwrap();
    let cc = Command::new("cc")
        .args([src.to_str().unwrap(), "-o", exe.to_str().unwrap()])
        .output()
        .expect("a C compiler (cc)");
    assert!(
        cc.status.success(),
        "compiling against comedilib.h failed (install libcomedi-dev: .ci/setup does): {}",
        String::from_utf8_lossy(&cc.stderr)
    );
    let out = Command::new(&exe).output().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| {
            let (k, v) = l.rsplit_once(' ').unwrap();
            (k.to_string(), v.parse().unwrap())
        })
        .collect()
}

#[test]
fn the_mirror_matches_comedi_h() {
    let c = c_values();
    let ours: Vec<(&str, usize)> = vec![
        ("comedi_devinfo", size_of::<ComediDevinfo>()),
        (
            "comedi_devinfo.n_subdevs",
            offset_of!(ComediDevinfo, n_subdevs),
        ),
        (
            "comedi_devinfo.driver_name",
            offset_of!(ComediDevinfo, driver_name),
        ),
        (
            "comedi_devinfo.board_name",
            offset_of!(ComediDevinfo, board_name),
        ),
        (
            "comedi_devinfo.read_subdevice",
            offset_of!(ComediDevinfo, read_subdevice),
        ),
        (
            "comedi_devinfo.write_subdevice",
            offset_of!(ComediDevinfo, write_subdevice),
        ),
        ("comedi_subdinfo", size_of::<ComediSubdinfo>()),
        ("comedi_subdinfo.n_chan", offset_of!(ComediSubdinfo, n_chan)),
        (
            "comedi_subdinfo.subd_flags",
            offset_of!(ComediSubdinfo, subd_flags),
        ),
        (
            "comedi_subdinfo.maxdata",
            offset_of!(ComediSubdinfo, maxdata),
        ),
        (
            "comedi_subdinfo.range_type",
            offset_of!(ComediSubdinfo, range_type),
        ),
        (
            "comedi_subdinfo.settling_time_0",
            offset_of!(ComediSubdinfo, settling_time_0),
        ),
        (
            "comedi_subdinfo.insn_bits_support",
            offset_of!(ComediSubdinfo, insn_bits_support),
        ),
        ("comedi_chaninfo", size_of::<ComediChaninfo>()),
        (
            "comedi_chaninfo.maxdata_list",
            offset_of!(ComediChaninfo, maxdata_list),
        ),
        (
            "comedi_chaninfo.flaglist",
            offset_of!(ComediChaninfo, flaglist),
        ),
        (
            "comedi_chaninfo.rangelist",
            offset_of!(ComediChaninfo, rangelist),
        ),
        ("comedi_rangeinfo", size_of::<ComediRangeinfo>()),
        (
            "comedi_rangeinfo.range_ptr",
            offset_of!(ComediRangeinfo, range_ptr),
        ),
        ("comedi_krange", size_of::<ComediKrange>()),
        ("comedi_krange.max", offset_of!(ComediKrange, max)),
        ("comedi_krange.flags", offset_of!(ComediKrange, flags)),
        ("comedi_insn", size_of::<ComediInsn>()),
        ("comedi_insn.n", offset_of!(ComediInsn, n)),
        ("comedi_insn.data", offset_of!(ComediInsn, data)),
        ("comedi_insn.subdev", offset_of!(ComediInsn, subdev)),
        ("comedi_insn.chanspec", offset_of!(ComediInsn, chanspec)),
        ("comedi_insnlist", size_of::<ComediInsnlist>()),
        ("comedi_insnlist.insns", offset_of!(ComediInsnlist, insns)),
        ("comedi_range", size_of::<ComediRange>()),
        ("comedi_range.max", offset_of!(ComediRange, max)),
        ("comedi_range.unit", offset_of!(ComediRange, unit)),
        ("comedi_polynomial_t", size_of::<ComediPolynomial>()),
        (
            "comedi_polynomial_t.expansion_origin",
            offset_of!(ComediPolynomial, expansion_origin),
        ),
        (
            "comedi_polynomial_t.order",
            offset_of!(ComediPolynomial, order),
        ),
        ("COMEDI_DEVINFO", COMEDI_DEVINFO as usize),
        ("COMEDI_SUBDINFO", COMEDI_SUBDINFO as usize),
        ("COMEDI_CHANINFO", COMEDI_CHANINFO as usize),
        ("COMEDI_RANGEINFO", COMEDI_RANGEINFO as usize),
        ("COMEDI_INSNLIST", COMEDI_INSNLIST as usize),
        ("COMEDI_INSN", COMEDI_INSN as usize),
        ("COMEDI_LOCK", COMEDI_LOCK as usize),
        ("COMEDI_UNLOCK", COMEDI_UNLOCK as usize),
        ("COMEDI_CANCEL", COMEDI_CANCEL as usize),
        ("COMEDI_POLL", COMEDI_POLL as usize),
        ("INSN_READ", INSN_READ as usize),
        ("INSN_WRITE", INSN_WRITE as usize),
        ("INSN_BITS", INSN_BITS as usize),
        ("INSN_CONFIG", INSN_CONFIG as usize),
        ("INSN_GTOD", INSN_GTOD as usize),
        ("SDF_SOFT_CALIBRATED", SDF_SOFT_CALIBRATED as usize),
        ("SDF_READABLE", SDF_READABLE as usize),
        ("SDF_WRITABLE", SDF_WRITABLE as usize),
        ("SDF_GROUND", SDF_GROUND as usize),
        ("SDF_DIFF", SDF_DIFF as usize),
        ("SDF_CMD", SDF_CMD as usize),
        ("COMEDI_SUBD_AI", COMEDI_SUBD_AI as usize),
        ("COMEDI_SUBD_AO", COMEDI_SUBD_AO as usize),
        ("COMEDI_SUBD_DIO", COMEDI_SUBD_DIO as usize),
        ("COMEDI_SUBD_CALIB", COMEDI_SUBD_CALIB as usize),
        ("COMEDI_SUBD_MEMORY", COMEDI_SUBD_MEMORY as usize),
        ("AREF_GROUND", AREF_GROUND as usize),
        ("AREF_DIFF", AREF_DIFF as usize),
        ("RF_EXTERNAL", RF_EXTERNAL as usize),
        ("CR_PACK(5, 3, 2)", cr_pack(5, 3, 2) as usize),
        ("COMEDI_NAMELEN", COMEDI_NAMELEN),
        ("COMEDI_TO_PHYSICAL", COMEDI_TO_PHYSICAL as usize),
        ("COMEDI_FROM_PHYSICAL", COMEDI_FROM_PHYSICAL as usize),
    ];
    for (name, v) in &ours {
        assert_eq!(
            c.get(*name),
            Some(v),
            "{name}: comedi.h says {:?}, we say {v}",
            c.get(*name)
        );
    }
    assert_eq!(
        c.len(),
        ours.len(),
        "every value printed by the C side is checked"
    );
}
