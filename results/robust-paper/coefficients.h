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
    {43.9727859f, -87.3504639f, 43.3871613f, -1f, 0f},  /* pid (pid) */
    {1.24551952f, -2.48228335f, 1.23711908f, -1.99964476f, 1f},  /* dipole1 (dipole) */
    {4.88228798f, -9.66267109f, 4.79112101f, -1.98926163f, 1f},  /* dipole2 (dipole) */
    {0.227953508f, 0.310427159f, 0.204183295f, -0.276556969f, 0.0191209391f},  /* notch (so2) */
    {0.753135145f, 1.50627029f, 0.753135145f, 1.46202648f, 0.550514162f},  /* rolloff (lowpass2) */
    {1.33118129f, 1.16612649f, 0.945180297f, 1.70052171f, 0.741966426f},  /* notch2 (so2) */
    {0.513102889f, 0.326090693f, 0.412720323f, -0.63240248f, 0.884316385f},  /* notch3 (so2) */
};

#endif /* HSTTUNE_ROBUST_PAPER_H */
