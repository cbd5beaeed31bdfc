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
    {24.244566f, -48.0891304f, 23.8540897f, -1f, 0f},  /* pid (pid) */
    {1.60934043f, -3.20897985f, 1.59998047f, -1.99965882f, 1f},  /* dipole1 (dipole) */
    {1.74339223f, -3.47627521f, 1.73325253f, -1.99963033f, 1f},  /* dipole1b (dipole) */
    {3.98324633f, -7.8734479f, 3.90093994f, -1.98926163f, 1f},  /* dipole2 (dipole) */
    {1.35357964f, 1.16783655f, 0.921071947f, 1.70052171f, 0.741966426f},  /* notch (so2) */
    {0.753135145f, 1.50627029f, 0.753135145f, 1.46202648f, 0.550514162f},  /* rolloff (lowpass2) */
    {0.381541729f, 0.520026982f, 0.343229681f, -0.639885783f, 0.884684145f},  /* notch2 (so2) */
    {0.302038938f, 0.197199062f, 0.248209611f, -0.271145582f, 0.018593166f},  /* notch3 (so2) */
};

#endif /* HSTTUNE_ROBUST_H */
