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
    {325.9552f, -650.275879f, 324.327118f, -1f, 0f},  /* pid (pid) */
    {0.436565816f, -0.867288351f, 0.431077838f, -1.99964476f, 1f},  /* dipole1 (dipole) */
    {2.09826517f, -4.18429089f, 2.09676409f, -1.98926163f, 1f},  /* dipole2 (dipole) */
    {0.181874305f, 0.202495918f, 0.181268319f, -1.28582585f, 0.85146445f},  /* notch (so2) */
    {0.090666987f, 0.181333974f, 0.090666987f, -0.638514161f, 0.00118213159f},  /* rolloff (lowpass2) */
};

#endif /* HSTTUNE_HINF_H */
