//! Every number taken from the paper (Grossard et al., "Modeling and robust control strategy
//! for a control-optimized piezoelectric microgripper"), in one place, each citing where it
//! comes from. Corrections follow `docs/paper-conventions.md` and are marked.

/// Sampling frequency of the rig, f_e (section III.A).
pub const SAMPLE_RATE_HZ: f64 = 20_000.0;
/// Linear power amplifier ratio, x50 (section III.A).
pub const AMPLIFIER_GAIN: f64 = 50.0;
/// Piezo voltage range, +-100 V (sections I and III.A).
pub const PIEZO_VOLTAGE_MAX_V: f64 = 100.0;
/// Symmetric stroke under +-100 V, from the FE model (section I).
pub const STROKE_UM: f64 = 10.51;
/// Gripping force under +-100 V (section I).
pub const BLOCKED_FORCE_N: f64 = 0.84;
/// Laser sensor resolution (section III.A).
pub const SENSOR_RESOLUTION_UM: f64 = 0.01;
/// Creep settling time "more than 180 s" (section III.B), used as the creep time constant.
pub const CREEP_TIME_CONSTANT_S: f64 = 180.0;

/// Anti-aliasing filter components, eq (1) and Fig. 5.
pub const FILTER_R_OHM: f64 = 2.2e3;
pub const FILTER_C1_F: f64 = 100e-9;
pub const FILTER_C2_F: f64 = 47e-9;

/// Table I: identified modal parameters of D(s).
pub const MODE1_ZETA: f64 = 0.0197;
pub const MODE1_WN_RAD_S: f64 = 1597.1;
pub const MODE2_ZETA: f64 = 0.0212;
pub const MODE2_WN_RAD_S: f64 = 5934.1;

/// Eq (5) numerator N(s) **as printed** (ascending: 1, s, s^2). Misprinted: its zeros sit at
/// 6661 rad/s, above the second resonance, contradicting the text. Kept as a named variant.
pub const EQ5_N_PRINTED: [f64; 3] = [1.0, 1.466e-6, 2.254e-8];
/// Eq (5) denominator M(s) (ascending: 1, s, ..., s^4).
pub const EQ5_M: [f64; 5] = [1.0, 3.178e-5, 4.206e-7, 3.499e-12, 1.113e-14];

/// Eq (6) Coleman hysteresis parameters as printed: a (um/V), b (um/V), alpha (1/V).
pub const COLEMAN_A_UM_V: f64 = 0.9998;
pub const COLEMAN_B_UM_V: f64 = 0.0635;
pub const COLEMAN_ALPHA_PER_V: f64 = 0.0140;

/// Section IV.C: nominal static gain alpha0 and uncertainty radius alphaE (um/V), eqs (8)-(9).
pub const ALPHA0_UM_V: f64 = 0.0640;
pub const ALPHA_E_UM_V: f64 = 0.0122;

/// Section V.A: PPF gain g, natural frequency w_f, damping xi_f (eq 13).
pub const PPF_GAIN: f64 = 4.7;
pub const PPF_WF_RAD_S: f64 = 2258.0;
pub const PPF_ZETA: f64 = 0.5;

/// Eq (16): H_L(s) = 2389 (1/s) (1 + 0.00012 s) / (1 + 0.00024 s).
pub const HAC_GAIN_PER_S: f64 = 2389.0;
pub const HAC_LEAD_S: f64 = 0.00012;
pub const HAC_LAG_S: f64 = 0.00024;

/// Section VI / Table II: the RST control horizon the conventions note uses (~3.5 ms).
pub const RST_TC_S: f64 = 3.47e-3;

/// Corrected eq (5) numerator N_c(s): the printed s and s^2 coefficients divided by alpha0
/// (docs/paper-conventions.md), which puts the antiresonance at 1685 rad/s, between the modes.
pub fn eq5_n_corrected() -> [f64; 3] {
    [
        1.0,
        EQ5_N_PRINTED[1] / ALPHA0_UM_V,
        EQ5_N_PRINTED[2] / ALPHA0_UM_V,
    ]
}

/// Modal gain k2 of eq (4), from the s^2 coefficient of N_c with k1 = 1 - k2:
/// k1 / wn2^2 + k2 / wn1^2 = N_c[2].
pub fn modal_k2() -> f64 {
    let (i1, i2) = (
        1.0 / (MODE1_WN_RAD_S * MODE1_WN_RAD_S),
        1.0 / (MODE2_WN_RAD_S * MODE2_WN_RAD_S),
    );
    (eq5_n_corrected()[2] - i2) / (i1 - i2)
}

/// Natural frequency and damping of one Sallen-Key section of eq (1):
/// wn = 1 / (R sqrt(C1 C2)), zeta = C2 R wn.
pub fn filter_section() -> (f64, f64) {
    let wn = 1.0 / (FILTER_R_OHM * (FILTER_C1_F * FILTER_C2_F).sqrt());
    (wn, FILTER_C2_F * FILTER_R_OHM * wn)
}

/// Compliance s_p of eq (2), estimated as stroke / blocked force (an assumption: the paper
/// gives no value). 12.5 um/N.
pub fn compliance_um_per_n() -> f64 {
    STROKE_UM / BLOCKED_FORCE_N
}

/// The paper's published results (for comparison in the report; never used to tune).
pub mod published {
    pub const HAC_LAC_GAIN_MARGIN_DB: f64 = 16.60;
    pub const HAC_LAC_PHASE_MARGIN_DEG: f64 = 78.62;
    pub const HAC_LAC_GAIN_CROSSOVER_RAD_S: f64 = 217.56;
    pub const PPF_MODE1_ZETA: f64 = 0.0314;
    pub const PPF_MODE2_ZETA: f64 = 0.0120;
    pub const HAC_LAC_T5_MS: f64 = 13.0;
    pub const RST_GAIN_MARGIN_DB: f64 = 23.22;
    pub const RST_PHASE_MARGIN_DEG: f64 = 82.30;
    pub const RST_GAIN_CROSSOVER_RAD_S: f64 = 25.0;
    pub const RST_T5_MS: f64 = 11.0;
}
