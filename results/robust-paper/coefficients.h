/* hsttune: K(z) of design 'robust-paper' as flown: 7 second-order
 * sections in cascade, sample time 0.025 s, computational delay 0.008 s,
 * matched mapping, derivative 'backward', float32 coefficients as stored.
 * Section i: y = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2) u; the gain
 * is folded into section 0.  Input: -theta (rad), output: the inertia-normalized
 * torque command (multiply by I = 77076 kg m^2 for N m), loop convention of eq. (7).
 */
#ifndef HSTTUNE_ROBUST_PAPER_H
#define HSTTUNE_ROBUST_PAPER_H

#define HSTTUNE_ROBUST_PAPER_SECTIONS 7
#define HSTTUNE_ROBUST_PAPER_SAMPLE_S 0.025

static const float hsttune_robust_paper_sos[7][5] = {
    {44.0177956f, -87.5536499f, 43.5453529f, -1f, 0f},  /* pid (pid) */
    {1.24290633f, -2.4738214f, 1.23127031f, -1.99964476f, 1f},  /* dipole1 (dipole) */
    {4.88228798f, -9.66267109f, 4.79112101f, -1.98926163f, 1f},  /* dipole2 (dipole) */
    {1.0567534f, 1.43911183f, 0.946622789f, 1.70052171f, 0.741966426f},  /* notch (so2) */
    {0.753135145f, 1.50627029f, 0.753135145f, 1.46202648f, 0.550514162f},  /* rolloff (lowpass2) */
    {0.304282099f, 0.193350911f, 0.244714051f, -0.276808709f, 0.019155765f},  /* notch2 (so2) */
    {0.484138131f, 0.42405057f, 0.343779236f, -0.632345676f, 0.884313583f},  /* notch3 (so2) */
};

#endif /* HSTTUNE_ROBUST_PAPER_H */
