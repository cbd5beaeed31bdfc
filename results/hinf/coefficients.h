/* hsttune: K(z) of design 'hinf' as flown: 5 second-order
 * sections in cascade, sample time 0.025 s, computational delay 0.008 s,
 * matched mapping, derivative 'backward', float32 coefficients as stored.
 * Section i: y = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2) u; the gain
 * is folded into section 0.  Input: -theta (rad), output: the inertia-normalized
 * torque command (multiply by I = 77076 kg m^2 for N m), loop convention of eq. (7).
 */
#ifndef HSTTUNE_HINF_H
#define HSTTUNE_HINF_H

#define HSTTUNE_HINF_SECTIONS 5
#define HSTTUNE_HINF_SAMPLE_S 0.025

static const float hsttune_hinf_sos[5][5] = {
    {300.870483f, -600.231201f, 299.367188f, -1f, 0f},  /* pid (pid) */
    {0.425323993f, -0.843069375f, 0.418100655f, -1.99964476f, 1f},  /* dipole1 (dipole) */
    {2.30135989f, -4.59040928f, 2.29978776f, -1.98926163f, 1f},  /* dipole2 (dipole) */
    {0.180204928f, 0.200646326f, 0.179613918f, -1.29169142f, 0.852156579f},  /* notch (so2) */
    {0.0923591629f, 0.184718326f, 0.0923591629f, -0.631573081f, 0.00100973819f},  /* rolloff (lowpass2) */
};

#endif /* HSTTUNE_HINF_H */
