//! `microgrip-design identify`: the paper's identification procedure (section IV) on whatever
//! backend a configuration names: the simulated plant, the emulated card, a real card. The same
//! code drives them all through the daemon's [`Backend`] interface, paced by the wall clock
//! when the backend's converters run on their own.
//!
//! It fits the quadrilateral of the 0.5 Hz +-100 V stationary loop (alpha0, alphaE), the
//! resonances and their -3 dB damping (the paper's method), then refines both modes and the
//! modal gains jointly by a least-squares fit of |D|, which puts the antiresonance and the
//! static gain where the measurement has them (the paper's criterion after Table I) without the
//! -3 dB method's bias next to an antiresonance, and writes the result as a RON fragment to
//! paste into `controller: (..)`.

use crate::hysteresis::{Quadrilateral, fit_quadrilateral_averaged};
use microgrip_config::{ArmSpec, Spec};
use microgrip_control::Complex;
use microgrip_control::analysis::Mode as PoleMode;
use microgrip_control::models::{Dynamics, ModalTerm, filter_tf};
use microgripd::backend::{Backend, BackendClock, IoOp};
use microgripd::clock::{now_ns, wait_until};
use std::f64::consts::PI;
use std::io::Write;

/// Ctrl-C and `kill` (or systemd's stop) end a measurement between two ticks instead of
/// killing the process with the piezo's last voltage on the card's outputs: once this has run,
/// the next tick of any drive ends it with an error, so the caller's backend is parked (closed
/// or dropped) and nothing half-done is written.
pub use microgrip_client::signals::stop_on_signals;

/// The error every drive returns once a stop was requested.
pub const STOPPED: &str =
    "stopped by a signal: the outputs are parked at 0 V and nothing was written";

/// A stall, in periods (200 us at 20 kHz): a measurement this old, or this many periods
/// without the loop. Shorter ones are the host's usual jitter and cost a fit nothing.
pub const STALL_PERIODS: u64 = 4;

/// One arm driven through a backend, one tick per call, paced when the backend is real.
pub struct Driver<'a, B: Backend> {
    backend: &'a mut B,
    arm: usize,
    spec: ArmSpec,
    tick_s: f64,
    period_ns: i64,
    spin_ns: i64,
    deadline: Option<i64>,
    /// The wall-clock origin of a paced drive (ns), for the excitation's true time.
    origin_ns: i64,
    last_v: f64,
    last_y: f64,
    pending_dac: [f64; 2],
    /// Ticks driven so far (the progress bar's unit).
    pub ticks: u64,
    /// Ticks whose input had no new conversion (the free-running conversion clock's phase
    /// near the loop's, or a converter or host stall): the last measurement was held, as the
    /// daemon does.
    pub held: u64,
    held_in_a_row: u64,
    /// Whether the last tick's measurement was a new conversion (not a held one).
    fresh: bool,
    /// Ticks whose measurement was [`STALL_PERIODS`] periods old or more: a card (or a
    /// converter) stalled. A held tick or a few in a row are no stall: the card's conversion
    /// clock runs free against the loop's, so while their phases meet about half the reads
    /// find the conversion of the period before, and on this kind of VM 1-2 % of the card's
    /// wake-ups are a period late.
    pub stale: u64,
    /// Periods skipped in stalls of the loop of [`STALL_PERIODS`] or more (a wake-up that
    /// came that late): the card's clock ran on, the loop did not see them, and the DAC held
    /// its voltage meanwhile.
    pub stalled: u64,
    /// Every period skipped because a wake-up came a whole period or more late.
    pub skipped: u64,
    /// Every voltage applied, when recording (`record`): what the arm went through.
    history: Option<Vec<f32>>,
    /// This phase's ticks for the raw log (`--save-raw`, `crate::raw_log`), with its name;
    /// None when the log is off or no phase was named.
    raw: Option<(&'static str, Vec<crate::raw_log::RawTick>)>,
}

impl<B: Backend> Drop for Driver<'_, B> {
    fn drop(&mut self) {
        if let Err(e) = self.end_phase() {
            eprintln!("microgrip-design: {e}");
        }
    }
}

impl<'a, B: Backend> Driver<'a, B> {
    pub fn new(backend: &'a mut B, spec: &Spec, arm: usize) -> Self {
        let paced = backend.clock() == BackendClock::Real;
        Driver {
            backend,
            arm,
            spec: spec.gripper.arms[arm],
            tick_s: spec.tick_s(),
            period_ns: spec.loop_.period_ns,
            spin_ns: spec.loop_.spin_ns,
            deadline: paced.then(|| now_ns() + spec.loop_.period_ns),
            origin_ns: now_ns(),
            last_v: 0.0,
            last_y: 0.0,
            pending_dac: [0.0; 2],
            ticks: 0,
            held: 0,
            held_in_a_row: 0,
            fresh: false,
            stale: 0,
            stalled: 0,
            skipped: 0,
            history: None,
            raw: None,
        }
    }

    /// Names the phase the next ticks belong to (`hysteresis`, `swept_sine`, `steps`, ...):
    /// with `--save-raw` they go to `/design/<arm>/<phase>` of the raw log, the ticks before
    /// being written first. Outside the paced loop: call it between drives.
    pub fn phase(&mut self, name: &'static str) -> Result<(), String> {
        self.end_phase()?;
        if crate::raw_log::active() {
            self.raw = Some((name, Vec::new()));
        }
        Ok(())
    }

    /// Writes the current phase's ticks to the raw log.
    fn end_phase(&mut self) -> Result<(), String> {
        match self.raw.take() {
            Some((name, ticks)) => {
                crate::raw_log::write_phase(["left", "right"][self.arm], name, &ticks)
            }
            None => Ok(()),
        }
    }

    /// From now on, keeps every voltage applied (piezo volts, 4 bytes a tick).
    pub fn record(&mut self) {
        self.history.get_or_insert_with(Vec::new);
    }

    /// The voltages applied since `record`, one per tick.
    pub fn take_history(&mut self) -> Vec<f32> {
        self.history.take().unwrap_or_default()
    }

    pub fn tick_s(&self) -> f64 {
        self.tick_s
    }

    /// Periods so far: the ticks driven and the ones skipped.
    pub fn periods(&self) -> u64 {
        self.ticks + self.skipped
    }

    /// Periods so far inside stalls of [`STALL_PERIODS`] or more: a measurement that old
    /// (`stale`), or a period the loop did not run in (`stalled`).
    pub fn disturbed(&self) -> u64 {
        self.stale + self.stalled
    }

    /// The largest amplitude the arm's voltage limits allow (V).
    pub fn max_amplitude_v(&self) -> f64 {
        self.spec.limits.max_v.min(-self.spec.limits.min_v)
    }

    /// One tick: applies `u_v` piezo volts (through the arm's voltage and slew limits) and
    /// returns the measured deflection (um).
    pub fn step(&mut self, u_v: f64) -> Result<f64, String> {
        if microgrip_client::signals::stop_requested() {
            return Err(STOPPED.to_string());
        }
        if let Some(d) = self.deadline {
            let woke = wait_until(d, self.spin_ns);
            // A missed period is skipped (the card's clock does not wait), never made up.
            let mut next = d + self.period_ns;
            if woke >= next {
                let missed = (woke - next) / self.period_ns + 1;
                self.skipped += missed as u64;
                if missed >= STALL_PERIODS as i64 {
                    self.stalled += missed as u64;
                }
                next += missed * self.period_ns;
            }
            self.deadline = Some(next);
        }
        let tick_time_ns = match self.deadline {
            // The deadline this tick woke for (the one before `deadline` was advanced).
            Some(next) => next - self.period_ns,
            None => self.origin_ns + self.ticks as i64 * self.period_ns,
        };
        let y = match self.backend.exchange(self.pending_dac) {
            Ok(volts) => {
                self.held_in_a_row = 0;
                self.fresh = true;
                self.spec.deflection_um(volts[self.arm])
            }
            // No new conversion: hold the last one, for at most a second in a row.
            Err(e)
                if e.op == IoOp::Read
                    && e.is_transient()
                    && self.held_in_a_row * self.period_ns as u64 <= 1_000_000_000 =>
            {
                self.held += 1;
                self.held_in_a_row += 1;
                // The run counts whole once it is a stall.
                if self.held_in_a_row == STALL_PERIODS {
                    self.stale += STALL_PERIODS;
                } else if self.held_in_a_row > STALL_PERIODS {
                    self.stale += 1;
                }
                self.fresh = false;
                self.last_y
            }
            Err(e) => return Err(e.to_string()),
        };
        self.last_y = y;
        let (u, _) = self.spec.limits.apply(u_v, self.last_v);
        self.last_v = u;
        if let Some(h) = &mut self.history {
            h.push(u as f32);
        }
        if let Some((_, raw)) = &mut self.raw {
            raw.push(crate::raw_log::RawTick {
                tick: self.ticks,
                log_time_ns: tick_time_ns.max(0) as u64,
                time_s: (tick_time_ns - self.origin_ns) as f64 * 1e-9,
                command_v: u,
                measured_um: y,
                fresh: self.fresh,
            });
        }
        self.pending_dac = [0.0; 2];
        self.pending_dac[self.arm] = self.spec.dac_v(u);
        self.ticks += 1;
        Ok(y)
    }

    /// The excitation's time of the next tick (s): on a real clock the wall time since the
    /// driver started (so the sine is true even when a wake-up is late), on the simulation
    /// the tick count.
    fn time_s(&self) -> f64 {
        match self.deadline {
            Some(d) => (d - self.origin_ns) as f64 * 1e-9,
            None => self.ticks as f64 * self.tick_s,
        }
    }

    /// Drives `u(t)` for about `duration_s` (whole ticks); `sink(t, u, y)` sees each tick
    /// whose measurement is a new conversion, `t` counted from the start of this drive. A
    /// held measurement (the converter or the host stalled) is left out: it would pair this
    /// tick's voltage with an older deflection, and the fits of identification take each
    /// pair as simultaneous.
    pub fn drive(
        &mut self,
        duration_s: f64,
        u: impl Fn(f64) -> f64,
        mut sink: impl FnMut(f64, f64, f64),
    ) -> Result<(), String> {
        let t0 = self.time_s();
        loop {
            let t = self.time_s() - t0;
            if t >= duration_s - 0.5 * self.tick_s {
                return Ok(());
            }
            let uk = u(t);
            let y = self.step(uk)?;
            if self.fresh {
                sink(t, uk, y);
            }
        }
    }

    /// Back to 0 V at the slew limit.
    pub fn rest(&mut self) -> Result<(), String> {
        while self.last_v != 0.0 {
            self.step(0.0)?;
        }
        Ok(())
    }
}

/// Progress of one long phase on stderr. On a terminal: a bar redrawn in place with the
/// elapsed time and an estimate of what is left, or, for a phase whose length is not known
/// in advance (a loop repeated until it converges), a counter with its note. Elsewhere (logs,
/// CI): one line when the phase starts and one when it ends, and nothing between.
pub struct Progress {
    what: &'static str,
    /// None: a counter (the length is not known).
    total: Option<usize>,
    started: std::time::Instant,
    tty: bool,
    quiet: bool,
    finished: bool,
}

impl Progress {
    /// A bar over `total` steps.
    pub fn new(what: &'static str, total: usize, quiet: bool) -> Self {
        Progress::start(what, Some(total.max(1)), quiet)
    }

    /// A counter, for a phase that ends when something converges.
    pub fn counter(what: &'static str, quiet: bool) -> Self {
        Progress::start(what, None, quiet)
    }

    fn start(what: &'static str, total: Option<usize>, quiet: bool) -> Self {
        // SAFETY: isatty only inspects the descriptor.
        let tty = unsafe { libc::isatty(2) } == 1;
        if !quiet && !tty {
            eprintln!("{what}: started");
        }
        Progress {
            what,
            total,
            started: std::time::Instant::now(),
            tty,
            quiet,
            finished: false,
        }
    }

    /// A note that must not be lost in the redraws (a retry), on its own line.
    pub fn say(&mut self, note: &str) {
        if self.quiet {
            return;
        }
        if self.tty {
            eprintln!("\r\x1b[K{}: {note}", self.what);
        } else {
            eprintln!("{}: {note}", self.what);
        }
    }

    pub fn update(&mut self, done: usize, note: &str) {
        if self.quiet || self.finished {
            return;
        }
        let elapsed = self.started.elapsed().as_secs_f64();
        match self.total {
            Some(total) if done >= total => {
                self.finished = true;
                if self.tty {
                    eprintln!(
                        "\r\x1b[K{} [{}] 100 % in {}  {note}",
                        self.what,
                        "#".repeat(30),
                        clock(elapsed)
                    );
                } else {
                    eprintln!("{}: done in {} ({note})", self.what, clock(elapsed));
                }
            }
            Some(total) if self.tty => {
                let frac = done as f64 / total as f64;
                let n = (frac * 30.0).round() as usize;
                let eta = if done > 0 {
                    clock(elapsed / frac * (1.0 - frac))
                } else {
                    "?".into()
                };
                eprint!(
                    "\r\x1b[K{} [{}{}] {:>3.0} %  {} elapsed, about {eta} left  {note}",
                    self.what,
                    "#".repeat(n),
                    "-".repeat(30 - n),
                    frac * 100.0,
                    clock(elapsed),
                );
            }
            None if self.tty => {
                eprint!("\r\x1b[K{} {}  {note}", self.what, clock(elapsed));
            }
            _ => {}
        }
        let _ = std::io::stderr().flush();
    }

    /// The end of a counter (or of a bar stopped early), with what it came to.
    pub fn finish(&mut self, note: &str) {
        if self.quiet || self.finished {
            return;
        }
        self.finished = true;
        let elapsed = clock(self.started.elapsed().as_secs_f64());
        if self.tty {
            eprintln!("\r\x1b[K{}: done in {elapsed}  {note}", self.what);
        } else {
            eprintln!("{}: done in {elapsed} ({note})", self.what);
        }
    }
}

/// Seconds as `42 s` or `3 min 05 s`.
fn clock(s: f64) -> String {
    if s < 60.0 {
        format!("{s:.0} s")
    } else {
        format!("{} min {:02.0} s", (s / 60.0).floor(), s % 60.0)
    }
}

/// The 0.5 Hz loop at `amplitude_v`, repeated until it closes on itself (the quadrilateral's
/// width changes by less than 3 nm, 0.2 % of it, for three periods in a row), then fitted.
pub fn identify_hysteresis<B: Backend>(
    d: &mut Driver<B>,
    amplitude_v: f64,
    frequency_hz: f64,
    quiet: bool,
) -> Result<Quadrilateral, String> {
    const MAX_PERIODS: usize = 400;
    d.phase("hysteresis")?;
    let per_period = (1.0 / (frequency_hz * d.tick_s())).round() as usize;
    let period_s = 1.0 / frequency_hz;
    let w = 2.0 * PI * frequency_hz;
    let mut last = f64::INFINITY;
    let mut calm = 0;
    // How many periods it takes is not known: a counter, not a percentage (a percentage
    // of the calm periods went back to 0 at every change).
    let mut progress = Progress::counter("identify: hysteresis loop", quiet);
    for period in 1..=MAX_PERIODS {
        let (mut us, mut ys) = (
            Vec::with_capacity(per_period),
            Vec::with_capacity(per_period),
        );
        d.drive(
            period_s,
            |t| amplitude_v * (w * t).sin(),
            |_, u, y| {
                us.push(u);
                ys.push(y);
            },
        )?;
        // Each vertex averaged over a 400th of the period on either side (0.5 Hz at 20 kHz:
        // 100 samples): the sensor's noise no longer decides when the loop has closed.
        let q = fit_quadrilateral_averaged(
            &us,
            &ys,
            amplitude_v,
            frequency_hz,
            period,
            per_period / 400,
        );
        let marker = q.alpha_e_um_v * amplitude_v;
        calm = if (marker - last).abs() < 3e-3 {
            calm + 1
        } else {
            0
        };
        last = marker;
        progress.update(
            period,
            &format!("period {period}: loop width {marker:.4} um, {calm} of 3 periods within 3 nm"),
        );
        if calm >= 3 {
            progress.finish(&format!(
                "closed after {period} periods, width {marker:.4} um"
            ));
            d.rest()?;
            return Ok(q);
        }
    }
    Err(format!(
        "the hysteresis loop did not close within {MAX_PERIODS} periods"
    ))
}

/// One point of the swept sine: the fundamental of the response, by a least-squares fit of
/// `a sin + b cos + c` to the samples at their true times (exact for uniform sampling, and
/// unbiased when a real clock makes the samples uneven).
fn response_at<B: Backend>(
    d: &mut Driver<B>,
    w: f64,
    amp_v: f64,
    progress: &mut Progress,
) -> Result<Complex, String> {
    // Settle five time constants of the slowest mode (zeta ~ 2 %), then integrate whole
    // periods (at least 50 ms of them).
    let settle_s = 0.16;
    let period_s = 2.0 * PI / w;
    let measure_s = (0.05 / period_s).ceil().max(4.0) * period_s;
    let tick_s = d.tick_s();
    let x = fit_with_retries(w, measure_s, tick_s, progress, |window_s| {
        let mut ys = Vec::with_capacity((window_s / tick_s) as usize + 2);
        let (disturbed0, periods0) = (d.disturbed(), d.periods());
        d.drive(
            settle_s + window_s,
            |t| amp_v * (w * t).sin(),
            |t, _, y| {
                if t >= settle_s {
                    ys.push((t, y))
                }
            },
        )?;
        Ok(PointSamples {
            samples: ys,
            disturbed: d.disturbed() - disturbed0,
            ticks: d.periods() - periods0,
        })
    })?;
    // Only the magnitude is used (peaks, bandwidths, the antiresonance), so the I/O delay is
    // not removed from the phase.
    Ok(x / amp_v)
}

/// Measurements of one point a stall starved of samples (seen once on the emulated card: "too
/// few samples at 2402 rad/s", and the whole run was lost) or disturbed are made again, at
/// most this many times in all, each retry said. On this kind of VM about one stall of 200 us
/// or more comes a second, so a 0.2 s point is clean four times in five.
pub const MEASURE_ATTEMPTS: usize = 5;

/// The share of a point's periods that may be inside stalls of the card or of the loop
/// (`Driver::disturbed`) before it is measured again: none. While the loop did not run, the
/// DAC held its voltage: the arm saw a step, not the sine, and a lightly damped mode rang
/// through the fit. Under 20 % of each CPU taken in 2 ms slices, one such point made a
/// "mode" at 482 rad/s; on a CI run, a point with a stall under 1 % of its periods made a
/// third "mode" at 2368 rad/s beside the first at 2062, and the arm was refused for it.
pub const MAX_DISTURBED_SHARE: f64 = 0.0;

/// A starved point's window doubles at most this many times.
const MAX_WINDOW_DOUBLINGS: usize = 2;

/// One measurement of a point: its samples, and how many of the drive's periods were disturbed
/// (inside stalls, `Driver::disturbed`) of how many it had (`ticks`: the periods, skipped
/// ones included).
pub struct PointSamples {
    pub samples: Vec<(f64, f64)>,
    pub disturbed: u64,
    pub ticks: u64,
}

/// The fundamental at `w` of the samples `measure(window_s)` returns. A measurement with
/// fewer than a quarter of the window's ticks is made again over a window twice as long (the
/// window doubles at most [`MAX_WINDOW_DOUBLINGS`] times); one with more than
/// [`MAX_DISTURBED_SHARE`] of its periods in stalls is made again as it was
/// (`MEASURE_ATTEMPTS` in all). When every attempt was disturbed, the least disturbed one is
/// kept, and that is said.
fn fit_with_retries(
    w: f64,
    mut window_s: f64,
    tick_s: f64,
    progress: &mut Progress,
    mut measure: impl FnMut(f64) -> Result<PointSamples, String>,
) -> Result<Complex, String> {
    let mut last_count = 0;
    let mut doublings = 0;
    // The least disturbed fit so far: (share disturbed, fit).
    let mut best: Option<(f64, Complex)> = None;
    for attempt in 1..=MEASURE_ATTEMPTS {
        let m = measure(window_s)?;
        let ys = &m.samples;
        let expected = window_s / tick_s;
        let mut fit = SineFit::default();
        for (t, y) in ys {
            fit.add(w * t, *y);
        }
        let share = m.disturbed as f64 / m.ticks.max(1) as f64;
        let again = attempt < MEASURE_ATTEMPTS;
        match fit.solve() {
            Some(x) if ys.len() as f64 >= 0.25 * expected => {
                if share <= MAX_DISTURBED_SHARE {
                    return Ok(x);
                }
                if best.is_none_or(|(s, _)| share < s) {
                    best = Some((share, x));
                }
                if again {
                    progress.say(&format!(
                        "{w:.0} rad/s: {} of its {} periods in stalls of the card or of the loop of 200 us or more: measuring it again (attempt {} of {MEASURE_ATTEMPTS})",
                        m.disturbed,
                        m.ticks,
                        attempt + 1
                    ));
                }
            }
            _ => {
                last_count = ys.len();
                if again {
                    if doublings < MAX_WINDOW_DOUBLINGS {
                        doublings += 1;
                        window_s *= 2.0;
                    }
                    progress.say(&format!(
                        "{w:.0} rad/s got {} samples of about {expected:.0}: measuring it again over {:.0} ms (attempt {} of {MEASURE_ATTEMPTS})",
                        ys.len(),
                        window_s * 1e3,
                        attempt + 1
                    ));
                }
            }
        }
    }
    if let Some((share, x)) = best {
        progress.say(&format!(
            "{w:.0} rad/s: every attempt had a stall; kept the least disturbed ({:.1} % of its periods)",
            share * 100.0
        ));
        return Ok(x);
    }
    Err(format!(
        "too few samples at {w:.0} rad/s: {last_count} in the last of {MEASURE_ATTEMPTS} attempts (the backend delivered too few readings: a stalled card or an overloaded host?)"
    ))
}

/// Least squares of x(t) = a sin(wt) + b cos(wt) + c at one frequency, sample by sample (the
/// swept sine's and the closed-loop sweep's, `loop_sweep.rs`).
#[derive(Default)]
pub struct SineFit {
    m: nalgebra::Matrix3<f64>,
    v: nalgebra::Vector3<f64>,
}

impl SineFit {
    /// One sample `x` at the excitation's phase `wt`.
    pub fn add(&mut self, phase: f64, x: f64) {
        let r = nalgebra::Vector3::new(phase.sin(), phase.cos(), 1.0);
        self.m += r * r.transpose();
        self.v += r * x;
    }

    /// The fundamental as a phasor a + jb, sin(wt) on the real axis (a sin + b cos =
    /// Im((a + jb) e^{jwt})); `None` with too few samples.
    pub fn solve(&self) -> Option<Complex> {
        let x = self.m.lu().solve(&self.v)?;
        Some(Complex::new(x[0], x[1]))
    }
}

/// How near a peak (relative frequency) the swept sine measures its points again when it
/// finds more modes than eq (4)'s two.
pub const PEAK_CONFIRMATION_SPAN: f64 = 0.05;

/// Points of the swept sine's scan under its coarse grid (200 to 600 rad/s).
pub const LOW_SCAN_POINTS: usize = 10;

/// Largest damping ratio the -3 dB method accepts as a structural mode.
pub const MAX_MODE_ZETA: f64 = 0.2;
/// Modes of the reduced model (eq 4: the two dominant ones).
pub const STRUCTURAL_MODES: usize = 2;
/// How far (peak over the higher of its two surrounding minima) a peak beyond the two most
/// prominent must stand to count as a structural mode: 8 dB (the paper's first mode stands
/// 3.5 over the antiresonance beside it). The randomized set's truths have two modes, and
/// tests/commission_set.rs fails on any third one found there.
const MIN_EXTRA_MODE_PROMINENCE: f64 = 2.5;

/// How far a peak stands out: its height over the higher of the two lowest points between it
/// and a higher peak (or the end) on either side. A resonance stands well out of its
/// antiresonance; a bump of noise on a resonance's flank barely does.
fn prominence(mag: &[f64], i: usize) -> f64 {
    let side = |range: &mut dyn Iterator<Item = usize>| {
        let mut low = mag[i];
        for j in range {
            if mag[j] > mag[i] {
                break;
            }
            low = low.min(mag[j]);
        }
        low
    };
    let (l, r) = (side(&mut (0..i).rev()), side(&mut (i + 1..mag.len())));
    mag[i] / l.max(r).max(f64::MIN_POSITIVE)
}

/// Peaks of |D| and their -3 dB bandwidths: zeta = (w2 - w1) / (2 w_peak). A local maximum
/// inside the -3 dB band of a higher peak is that peak's noise, not another mode; of the rest,
/// the most prominent are the structural modes.
pub fn modes_from_response(ws: &[f64], mag: &[f64]) -> Vec<PoleMode> {
    // (prominence, band low, band high, mode, peak magnitude)
    let mut found: Vec<(f64, f64, f64, PoleMode, f64)> = Vec::new();
    for i in 1..ws.len() - 1 {
        if mag[i] > mag[i - 1] && mag[i] >= mag[i + 1] {
            let half = mag[i] / 2f64.sqrt();
            let cross = |range: &mut dyn Iterator<Item = usize>| -> Option<f64> {
                let mut prev = i;
                for j in range {
                    if mag[j] < half {
                        let f = (mag[prev] - half) / (mag[prev] - mag[j]);
                        return Some(ws[prev] + f * (ws[j] - ws[prev]));
                    }
                    prev = j;
                }
                None
            };
            if let (Some(w1), Some(w2)) = (cross(&mut (0..i).rev()), cross(&mut (i + 1..ws.len())))
            {
                let zeta = (w2 - w1) / (2.0 * ws[i]);
                // Only lightly damped resonances are structural modes; a broad bump is noise
                // (where the F(s) compensation amplifies the sensor's quantization).
                if zeta < MAX_MODE_ZETA {
                    let mode = PoleMode {
                        wn_rad_s: ws[i] / (1.0 - 2.0 * zeta * zeta).sqrt(),
                        zeta,
                    };
                    found.push((prominence(mag, i), w1, w2, mode, mag[i]));
                }
            }
        }
    }
    let mut kept: Vec<(f64, PoleMode)> = found
        .iter()
        .filter(|(_, _, _, p, m)| {
            !found
                .iter()
                .any(|(_, lo, hi, _, m2)| m2 > m && p.wn_rad_s > *lo && p.wn_rad_s < *hi)
        })
        .map(|f| (f.0, f.3))
        .collect();
    // The reduced model has the dominant modes (eq 4): the most prominent peaks, in frequency
    // order. Beyond those two, a peak standing `MIN_EXTRA_MODE_PROMINENCE` over its
    // surroundings is a mode too, returned for commissioning to judge (a third mode near the
    // first is a plant the method cannot handle); lesser ones are noise (where F(s)
    // attenuates the response, or on a flank).
    kept.sort_by(|a, b| b.0.total_cmp(&a.0));
    let extra = kept
        .iter()
        .skip(STRUCTURAL_MODES)
        .take_while(|k| k.0 >= MIN_EXTRA_MODE_PROMINENCE)
        .count();
    kept.truncate(STRUCTURAL_MODES + extra);
    kept.sort_by(|a, b| a.1.wn_rad_s.total_cmp(&b.1.wn_rad_s));
    kept.into_iter().map(|k| k.1).collect()
}

/// The modal gain k2 of eq (4) from the antiresonance `wa` between the modes `w1 < w2` (the
/// undamped D vanishes there) with k1 = 1 - k2: the paper's way of fixing k1 and k2.
pub fn modal_gain_from_antiresonance(w1: f64, w2: f64, wa: f64) -> f64 {
    let x = wa * wa;
    (1.0 - x / (w2 * w2)) / (x / (w1 * w1) - x / (w2 * w2))
}

pub struct ModalIdentification {
    /// The resonances by the paper's -3 dB method.
    pub modes: Vec<PoleMode>,
    /// The deepest minimum of |D| between the first two modes (rad/s).
    pub antiresonance_rad_s: Option<f64>,
    /// The two modes and the second's modal gain, refined by the joint least-squares fit of
    /// |D| ([`fit_modes`]), when two modes were found.
    pub fitted: Option<(PoleMode, PoleMode, f64)>,
    pub static_gain_um_v: f64,
    /// The measured |D(jw)| (normalized to the static gain) at each frequency (rad/s).
    pub points: Vec<(f64, f64)>,
}

/// |D(jw)| of two modal terms with gains 1 - k2 and k2.
fn modal_magnitude(m1: &PoleMode, m2: &PoleMode, k2: f64, w: f64) -> f64 {
    let term = |m: &PoleMode, k: f64| {
        let x = w / m.wn_rad_s;
        Complex::new(k, 0.0) / Complex::new(1.0 - x * x, 2.0 * m.zeta * x)
    };
    (term(m1, 1.0 - k2) + term(m2, k2)).norm()
}

/// Refines two modes and the modal gain together: the least-squares fit of the measured |D|
/// (log magnitude) by Nelder-Mead, started from the -3 dB estimates. The -3 dB method is biased
/// where a mode sits next to an antiresonance (mode 1 here); the joint fit is not.
pub fn fit_modes(
    m1: &PoleMode,
    m2: &PoleMode,
    ws: &[f64],
    mag: &[f64],
) -> (PoleMode, PoleMode, f64) {
    let unpack = |p: &[f64]| {
        (
            PoleMode {
                wn_rad_s: p[0].exp(),
                zeta: p[1].exp(),
            },
            PoleMode {
                wn_rad_s: p[2].exp(),
                zeta: p[3].exp(),
            },
            1.0 / (1.0 + (-p[4]).exp()),
        )
    };
    let cost = |p: &[f64]| -> f64 {
        let (a, b, k2) = unpack(p);
        ws.iter()
            .zip(mag)
            .filter(|(_, m)| **m > 0.0)
            .map(|(w, m)| (modal_magnitude(&a, &b, k2, *w).ln() - m.ln()).powi(2))
            .sum()
    };
    // Start from the -3 dB modes and an even split of the gain (logit 0).
    let x0 = [
        m1.wn_rad_s.ln(),
        m1.zeta.ln(),
        m2.wn_rad_s.ln(),
        m2.zeta.ln(),
        0.0,
    ];
    let (best, _) = microgrip_control::optimize::nelder_mead(
        cost,
        &x0,
        &[0.02, 0.3, 0.02, 0.3, 1.0],
        1e-12,
        4000,
    );
    // The two terms are interchangeable in |D|: name them in frequency order.
    let (a, b, k2) = unpack(&best);
    if a.wn_rad_s <= b.wn_rad_s {
        (a, b, k2)
    } else {
        (b, a, 1.0 - k2)
    }
}

impl ModalIdentification {
    /// The antiresonance of the fitted model (rad/s): where its D(s) has its zeros.
    pub fn fitted_antiresonance_rad_s(&self) -> Option<f64> {
        self.dynamics()?
            .tf()
            .zeros()
            .iter()
            .filter(|z| z.im > 0.0)
            .map(|z| z.norm())
            .next()
    }

    /// The identified D(s) (two modes and their fitted gains), if both modes were found.
    pub fn dynamics(&self) -> Option<Dynamics> {
        let (m1, m2, k2) = self.fitted.as_ref()?;
        let k2 = *k2;
        let d = Dynamics::Modal([
            ModalTerm {
                gain: 1.0 - k2,
                wn_rad_s: m1.wn_rad_s,
                zeta: m1.zeta,
            },
            ModalTerm {
                gain: k2,
                wn_rad_s: m2.wn_rad_s,
                zeta: m2.zeta,
            },
        ]);
        d.validate().ok().map(|_| d)
    }
}

/// Swept sine of small amplitude (hysteresis negligible), F(s) compensated (its components
/// are known), peaks and -3 dB bandwidths of |D|, then the antiresonance between them.
/// `coarse_points` log-spaced frequencies from 600 to 10^4 rad/s (120 by default), refined
/// around each peak and dip.
pub fn identify_modes<B: Backend>(
    d: &mut Driver<B>,
    amp_v: f64,
    coarse_points: usize,
    quiet: bool,
) -> Result<ModalIdentification, String> {
    d.phase("swept_sine")?;
    let f = filter_tf();
    let w_dc = 2.0 * PI * 5.0;
    let mut progress = Progress::counter("identify: static gain at 5 Hz", quiet);
    let dc = response_at(d, w_dc, amp_v, &mut progress)?.norm() / f.freq(w_dc).norm();
    progress.finish(&format!("{:.4} um/V", dc));
    // The coarse grid from 600 rad/s, and below it a sparser scan down to 200 rad/s: no mode
    // of this family sits there, and one that does is found and named (the design refuses a
    // first mode under 500 rad/s) instead of being missed.
    let low: Vec<f64> = (0..LOW_SCAN_POINTS)
        .map(|i| 200.0 * (600.0f64 / 200.0).powf(i as f64 / LOW_SCAN_POINTS as f64))
        .collect();
    let mut ws: Vec<f64> = low
        .into_iter()
        .chain(
            (0..coarse_points)
                .map(|i| 600.0 * (10_000.0f64 / 600.0).powf(i as f64 / (coarse_points - 1) as f64)),
        )
        .collect();
    let coarse_points = ws.len();
    // Refine each feature with half as many points as the coarse grid has (60 at most).
    let fine_per_feature = (coarse_points / 2).clamp(10, 60);
    // Two peaks and one dip refined: the bar's total is known up front.
    let total = coarse_points + 3 * (fine_per_feature + 1);
    let mut progress = Progress::new("identify: swept sine", total, quiet);
    let mut done = 0;
    let mut measure = |d: &mut Driver<B>, w: f64, done: &mut usize| -> Result<f64, String> {
        let r = response_at(d, w, amp_v, &mut progress).map(|r| (r / f.freq(w)).norm() / dc);
        *done += 1;
        progress.update(*done, &format!("{w:.0} rad/s"));
        r
    };
    let coarse: Vec<f64> = ws
        .iter()
        .map(|&w| measure(d, w, &mut done))
        .collect::<Result<_, _>>()?;
    // Refine around each coarse peak, and around the dip between the first two peaks.
    let peaks: Vec<usize> = (1..ws.len() - 1)
        .filter(|&i| coarse[i] > coarse[i - 1] && coarse[i] >= coarse[i + 1])
        .collect();
    let mut features = peaks.clone();
    if peaks.len() >= 2 {
        let dip = (peaks[0]..=peaks[1])
            .min_by(|&a, &b| coarse[a].total_cmp(&coarse[b]))
            .expect("non-empty");
        features.push(dip);
    }
    let mut fine = Vec::new();
    for i in features {
        let (lo, hi) = (ws[i - 1], ws[(i + 1).min(ws.len() - 1)]);
        fine.extend(
            (0..=fine_per_feature).map(|k| lo + (hi - lo) * k as f64 / fine_per_feature as f64),
        );
    }
    let mut all: Vec<(f64, f64)> = ws.iter().copied().zip(coarse.iter().copied()).collect();
    for w in fine {
        all.push((w, measure(d, w, &mut done)?));
    }
    progress.update(total, "done");
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    all.dedup_by(|a, b| a.0 == b.0);
    ws = all.iter().map(|p| p.0).collect();
    let mut mag: Vec<f64> = all.iter().map(|p| p.1).collect();
    let mut modes = modes_from_response(&ws, &mag);
    // More modes than eq (4)'s two make commissioning refuse the arm (a third near the
    // first) or widen its model: before that, the points around each peak are measured twice
    // more and the median of the three kept, so that one point a stall or a transient spoiled
    // cannot make a mode. (On a CI run a third "mode" at 2368 rad/s beside the first at 2062
    // came from such a point.)
    if modes.len() > STRUCTURAL_MODES {
        let near: Vec<usize> = (0..ws.len())
            .filter(|&k| {
                modes
                    .iter()
                    .any(|m| (ws[k] / m.wn_rad_s - 1.0).abs() <= PEAK_CONFIRMATION_SPAN)
            })
            .collect();
        let mut again = Progress::new("identify: swept sine, the peaks again", near.len(), quiet);
        again.say(&format!(
            "{} modes found, more than eq (4)'s {STRUCTURAL_MODES}: the {} points within {:.0} % of a peak are measured twice more, and each keeps the median of its three",
            modes.len(),
            near.len(),
            PEAK_CONFIRMATION_SPAN * 100.0
        ));
        for (n, &k) in near.iter().enumerate() {
            let w = ws[k];
            let mut three = [mag[k], 0.0, 0.0];
            for x in &mut three[1..] {
                *x = (response_at(d, w, amp_v, &mut again)? / f.freq(w)).norm() / dc;
            }
            three.sort_by(f64::total_cmp);
            mag[k] = three[1];
            again.update(n + 1, &format!("{w:.0} rad/s"));
        }
        again.finish(&format!("{} points", near.len()));
        modes = modes_from_response(&ws, &mag);
    }
    let antiresonance_rad_s = if modes.len() >= 2 {
        ws.iter()
            .zip(&mag)
            .filter(|(w, _)| **w > modes[0].wn_rad_s && **w < modes[1].wn_rad_s)
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map(|(w, _)| *w)
    } else {
        None
    };
    let fitted = (modes.len() >= 2).then(|| fit_modes(&modes[0], &modes[1], &ws, &mag));
    d.rest()?;
    Ok(ModalIdentification {
        modes,
        antiresonance_rad_s,
        fitted,
        static_gain_um_v: dc,
        points: ws.iter().copied().zip(mag.iter().copied()).collect(),
    })
}

/// The RON fragment of the fitted design model, to paste into `controller: (..)`.
pub fn ron_fragment(
    header: &str,
    q: &Quadrilateral,
    m: &ModalIdentification,
) -> Result<String, String> {
    let dyn_ = m.dynamics().ok_or_else(|| {
        format!(
            "the swept sine did not find two lightly damped modes and an antiresonance ({} modes)",
            m.modes.len()
        )
    })?;
    let Dynamics::Modal([m1, m2]) = dyn_ else {
        unreachable!("identification gives the modal form")
    };
    let term = |t: &ModalTerm| {
        format!(
            "        (gain: {:.4}, wn_rad_s: {:.1}, zeta: {:.4}),\n",
            t.gain, t.wn_rad_s, t.zeta
        )
    };
    Ok(format!(
        "{header}// Paste into the `controller: (..)` section of the config.\nalpha0_um_v: {:.4},\nalpha_e_um_v: {:.4},\ndynamics: Modal([\n{}{}]),\n",
        q.alpha0_um_v,
        q.alpha_e_um_v,
        term(&m1),
        term(&m2)
    ))
}

#[cfg(test)]
mod retry_tests {
    use super::*;

    fn undisturbed(samples: Vec<(f64, f64)>) -> PointSamples {
        let ticks = samples.len() as u64;
        PointSamples {
            samples,
            disturbed: 0,
            ticks,
        }
    }

    /// A point whose drive the host disturbed (here 5 % of its ticks, with a response that a
    /// held voltage spoiled) is measured again, and the undisturbed attempt's fit is kept;
    /// when every attempt is disturbed the least disturbed one is, and it is said.
    #[test]
    fn a_point_the_host_disturbed_is_measured_again() {
        let (w, tick_s) = (1000.0, 50e-6);
        let sine = |window_s: f64, a: f64| -> Vec<(f64, f64)> {
            (0..(window_s / tick_s) as usize)
                .map(|k| {
                    let t = k as f64 * tick_s;
                    (t, a * (w * t).sin())
                })
                .collect()
        };
        let mut attempts = 0;
        let mut p = Progress::counter("test", true);
        let x = fit_with_retries(w, 0.05, tick_s, &mut p, |win| {
            attempts += 1;
            let samples = sine(win, if attempts == 1 { 0.5 } else { 1.0 });
            let ticks = samples.len() as u64;
            Ok(PointSamples {
                samples,
                disturbed: if attempts == 1 { ticks / 20 } else { 0 },
                ticks,
            })
        })
        .unwrap();
        assert_eq!(attempts, 2);
        assert!((x.re - 1.0).abs() < 1e-6, "the undisturbed fit: {x}");
        // Disturbed each time: 3 %, 2 %, 4 %, 5 %, 6 %: the second is kept.
        let mut attempts = 0;
        let x = fit_with_retries(w, 0.05, tick_s, &mut p, |win| {
            attempts += 1;
            let samples = sine(win, attempts as f64);
            let ticks = samples.len() as u64;
            Ok(PointSamples {
                samples,
                disturbed: ticks * [3, 2, 4, 5, 6][attempts - 1] / 100,
                ticks,
            })
        })
        .unwrap();
        assert_eq!(attempts, MEASURE_ATTEMPTS);
        assert!((x.re - 2.0).abs() < 1e-6, "the least disturbed: {x}");
    }

    /// A window starved by a stall (a handful of samples, as "too few samples at 2402 rad/s"
    /// once on the emulated card) is measured again over a longer one, and the fit is the
    /// full window's; a point that stays starved fails after the last attempt, saying why.
    #[test]
    fn a_point_starved_by_a_stall_is_measured_again() {
        let (w, tick_s) = (2402.0, 50e-6);
        let sine = |window_s: f64, every: usize| -> Vec<(f64, f64)> {
            (0..(window_s / tick_s) as usize)
                .step_by(every)
                .map(|k| {
                    let t = k as f64 * tick_s;
                    (t, 0.7 * (w * t).sin() + 0.2 * (w * t).cos())
                })
                .collect()
        };
        let mut windows = Vec::new();
        let mut p = Progress::counter("test", true);
        // First a stall: 3 samples of 1000. Then the full longer window.
        let x = fit_with_retries(w, 0.05, tick_s, &mut p, |win| {
            windows.push(win);
            Ok(undisturbed(if windows.len() == 1 {
                sine(win, 400)
            } else {
                sine(win, 1)
            }))
        })
        .unwrap();
        assert_eq!(windows, vec![0.05, 0.1]);
        assert!(
            (x.re - 0.7).abs() < 1e-6 && (x.im - 0.2).abs() < 1e-6,
            "{x}"
        );
        // Starved every time: an error that says what happened.
        let e = fit_with_retries(w, 0.05, tick_s, &mut p, |win| {
            Ok(undisturbed(sine(win, 500)))
        })
        .unwrap_err();
        assert!(
            e.contains("too few samples at 2402 rad/s")
                && e.contains(&format!("{MEASURE_ATTEMPTS} attempts")),
            "{e}"
        );
    }
}
