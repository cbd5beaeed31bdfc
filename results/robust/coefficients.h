/* hsttune: K(z) of design 'robust' as flown: 8 second-order
 * sections in cascade, sample time 0.025 s, computational delay 0.008 s,
 * matched mapping, derivative 'backward', float32 coefficients as stored.
 * Section i: y = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2) u; the gain
 * is folded into section 0.  Input: -theta (rad), output: the inertia-normalized
 * torque command (multiply by I = 77076 kg m^2 for N m), loop convention of eq. (7).
 */
#ifndef HSTTUNE_ROBUST_H
#define HSTTUNE_ROBUST_H

#define HSTTUNE_ROBUST_SECTIONS 8
#define HSTTUNE_ROBUST_SAMPLE_S 0.025

static const float hsttune_robust_sos[8][5] = {
    {41.3994713f, -82.400238f, 41.0102539f, -1f, 0f},  /* pid (pid) */
    {1.684793f, -3.35966754f, 1.67521584f, -1.99965882f, 1f},  /* dipole1 (dipole) */
    {0.724484742f, -1.4415797f, 0.717464566f, -1.99963033f, 1f},  /* dipole1b (dipole) */
    {5.05978107f, -9.66904831f, 4.62000513f, -1.98926163f, 1f},  /* dipole2 (dipole) */
    {0.991998672f, 1.35979271f, 0.843377709f, 1.56536877f, 0.62980032f},  /* notch (so2) */
    {0.219160944f, 0.438321888f, 0.219160944f, -0.127414867f, 0.00405863672f},  /* rolloff (lowpass2) */
    {1.14985502f, 1.14316761f, 0.902146339f, 1.56536877f, 0.62980032f},  /* notch2 (so2) */
    {0.484287739f, 0.316825509f, 0.412396997f, -0.672798038f, 0.886308253f},  /* notch3 (so2) */
};

#endif /* HSTTUNE_ROBUST_H */
