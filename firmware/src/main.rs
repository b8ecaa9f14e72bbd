//! microgrip-core on a Cortex-M7 under QEMU (mps2-an500): replays a recorded sensor trace
//! through both arms' loops and writes the commands back, counting the instructions of every
//! two-arm step.
//!
//! Files, over semihosting, in QEMU's working directory (`tests/firmware_qemu.rs` writes them):
//! - `loops.bin`: both arms' `ArmLoop`s as the host built them (postcard);
//! - `events.bin`: the commands and the ticks they come at (postcard `ReplayEvent`s, one
//!   after another);
//! - `trace.bin`: per tick, both arms' measured deflections (two little-endian f64, um);
//! - out: `outputs.bin`, per tick and arm `replay::output_of` (little-endian f64).
//!
//! The instruction count: QEMU runs with `-icount shift=0`, one nanosecond of its virtual clock
//! per instruction, and the SysTick counts the virtual clock at 25 MHz: 40 instructions per
//! count. A calibration loop of a known number of instructions is measured first and printed,
//! so that a reader (and the test) can check the conversion.

#![no_std]
#![no_main]

use cortex_m::peripheral::{SYST, syst::SystClkSource};
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln, syscall};
use microgrip_core::replay::{OUTPUT_F64S_PER_ARM, Replay, ReplayEvent, output_of, step_both};
use microgrip_core::{ArmLoop, Mode};
use panic_semihosting as _;

/// Nanoseconds of QEMU's virtual clock (instructions, at `-icount shift=0`) per SysTick count:
/// the mps2 boards' 25 MHz system clock.
const INSTRUCTIONS_PER_COUNT: u64 = 40;
const MAX_TRACE_BYTES: usize = 1 << 20;
const MAX_LOOPS_BYTES: usize = 1 << 16;
const MAX_EVENTS: usize = 256;
/// Ticks of output written per semihosting call.
const OUT_CHUNK_TICKS: usize = 256;

static mut TRACE: [u8; MAX_TRACE_BYTES] = [0; MAX_TRACE_BYTES];
static mut LOOPS: [u8; MAX_LOOPS_BYTES] = [0; MAX_LOOPS_BYTES];
static mut EVENTS: [u8; 1 << 14] = [0; 1 << 14];
static mut OUT: [u8; OUT_CHUNK_TICKS * 2 * OUTPUT_F64S_PER_ARM * 8] =
    [0; OUT_CHUNK_TICKS * 2 * OUTPUT_F64S_PER_ARM * 8];

/// Instructions per step, for one kind of step (mode, shaped or not).
#[derive(Clone, Copy)]
struct Cost {
    steps: u64,
    total: u64,
    max: u64,
}

#[entry]
fn main() -> ! {
    let mut cp = cortex_m::Peripherals::take().unwrap();
    cp.SYST.set_clock_source(SystClkSource::Core);
    cp.SYST.set_reload(0x00FF_FFFF);
    cp.SYST.clear_current();
    cp.SYST.enable_counter();

    // The conversion, checked on a loop of 2 instructions per iteration (subs, bne).
    let iterations: u32 = 100_000;
    let t0 = SYST::get_current();
    // SAFETY: a register-only countdown loop; it touches no memory.
    unsafe {
        core::arch::asm!("1:", "subs {0}, {0}, #1", "bne 1b", inout(reg) iterations => _);
    }
    let calibration = elapsed(t0, SYST::get_current());
    hprintln!(
        "calibration: {} instructions counted for {} executed",
        calibration,
        2 * iterations as u64
    );

    // SAFETY: main is the only code that runs (no interrupts are enabled); each buffer is
    // borrowed once, here. (Through a raw pointer: edition 2024 refuses `&mut` of a `static mut`.)
    #[allow(clippy::deref_addrof)]
    let (trace, loops_buf, events_buf, out) = unsafe {
        (
            &mut *(&raw mut TRACE),
            &mut *(&raw mut LOOPS),
            &mut *(&raw mut EVENTS),
            &mut *(&raw mut OUT),
        )
    };
    let trace_len = read_file(c"trace.bin", trace);
    let loops_len = read_file(c"loops.bin", loops_buf);
    let events_len = read_file(c"events.bin", events_buf);
    let mut loops: [ArmLoop; 2] = match postcard::from_bytes(&loops_buf[..loops_len]) {
        Ok(l) => l,
        Err(_) => fail("loops.bin does not decode"),
    };
    let mut events = [ReplayEvent {
        tick: 0,
        command: microgrip_core::ArmLoopCommand::StopAtSlewLimit,
    }; MAX_EVENTS];
    let mut n_events = 0;
    let mut rest = &events_buf[..events_len];
    while !rest.is_empty() {
        if n_events == MAX_EVENTS {
            fail("more than MAX_EVENTS events");
        }
        match postcard::take_from_bytes::<ReplayEvent>(rest) {
            Ok((e, r)) => {
                events[n_events] = e;
                n_events += 1;
                rest = r;
            }
            Err(_) => fail("events.bin does not decode"),
        }
    }
    let ticks = trace_len / 16;
    hprintln!(
        "replay: {} ticks, {} events, loops of {} bytes",
        ticks,
        n_events,
        loops_len
    );

    let out_fd = open(c"outputs.bin", 5); // "wb"
    let mut replay = Replay::new(&events[..n_events]);
    // Per mode code and shaped: HAC/LAC and RST, plain and shaped, and the rest.
    let mut costs = [[Cost {
        steps: 0,
        total: 0,
        max: 0,
    }; 2]; Mode::ALL.len()];
    let mut in_chunk = 0;
    for k in 0..ticks {
        replay.commands_until(k as u32, &mut loops);
        let at = k * 16;
        let y = [f64_at(trace, at), f64_at(trace, at + 8)];
        let t0 = SYST::get_current();
        let cmds = step_both(&mut loops, y);
        let cost = elapsed(t0, SYST::get_current());
        let c = &mut costs[loops[0].mode() as usize][cmds[0].shaped as usize];
        c.steps += 1;
        c.total += cost;
        c.max = c.max.max(cost);
        for (a, cmd) in cmds.iter().enumerate() {
            for (j, v) in output_of(cmd).iter().enumerate() {
                let o = ((in_chunk * 2 + a) * OUTPUT_F64S_PER_ARM + j) * 8;
                out[o..o + 8].copy_from_slice(&v.to_le_bytes());
            }
        }
        in_chunk += 1;
        if in_chunk == OUT_CHUNK_TICKS || k + 1 == ticks {
            write(out_fd, &out[..in_chunk * 2 * OUTPUT_F64S_PER_ARM * 8]);
            in_chunk = 0;
        }
    }
    close(out_fd);
    for m in Mode::ALL {
        for (shaped, c) in costs[m as usize].iter().enumerate() {
            if c.steps > 0 {
                hprintln!(
                    "cost: mode={} shaped={} steps={} mean={} max={}",
                    m.name(),
                    shaped,
                    c.steps,
                    c.total / c.steps,
                    c.max
                );
            }
        }
    }
    hprintln!("replay: done");
    debug::exit(debug::EXIT_SUCCESS);
    loop {
        cortex_m::asm::wfi();
    }
}

/// Instructions between two SysTick readings (it counts down, 24 bits).
fn elapsed(start: u32, end: u32) -> u64 {
    (start.wrapping_sub(end) & 0x00FF_FFFF) as u64 * INSTRUCTIONS_PER_COUNT
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    let mut x = [0u8; 8];
    x.copy_from_slice(&b[at..at + 8]);
    f64::from_le_bytes(x)
}

fn fail(why: &str) -> ! {
    hprintln!("replay: error: {}", why);
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}

/// Semihosting SYS_OPEN; mode 1 is "rb", 5 is "wb".
fn open(name: &core::ffi::CStr, mode: usize) -> usize {
    let bytes = name.to_bytes();
    // SAFETY: the name is NUL-terminated and outlives the call; the host only reads it.
    let fd = unsafe { syscall!(OPEN, bytes.as_ptr(), mode, bytes.len()) };
    if fd == usize::MAX {
        fail("cannot open a file over semihosting");
    }
    fd
}

fn close(fd: usize) {
    // SAFETY: fd came from SYS_OPEN.
    unsafe { syscall!(CLOSE, fd) };
}

/// The whole file into `buf`; its length.
fn read_file(name: &core::ffi::CStr, buf: &mut [u8]) -> usize {
    let fd = open(name, 1);
    // SAFETY: fd came from SYS_OPEN.
    let len = unsafe { syscall!(FLEN, fd) };
    if len > buf.len() {
        fail("a file is larger than its buffer");
    }
    // SAFETY: the host writes at most `len` bytes into `buf`, which holds them.
    let not_read = unsafe { syscall!(READ, fd, buf.as_mut_ptr(), len) };
    if not_read != 0 {
        fail("a short read over semihosting");
    }
    close(fd);
    len
}

fn write(fd: usize, bytes: &[u8]) {
    // SAFETY: the host only reads `bytes` during the call.
    let not_written = unsafe { syscall!(WRITE, fd, bytes.as_ptr(), bytes.len()) };
    if not_written != 0 {
        fail("a short write over semihosting");
    }
}
