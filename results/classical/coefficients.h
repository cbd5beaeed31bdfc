/* hsttune: K(z) of design 'classical' as flown: 4 second-order
 * sections in cascade, sample time 0.025 s, computational delay 0.008 s,
 * matched mapping, derivative 'backward', float32 coefficients as stored.
 * Section i: y = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2) u; the gain
 * is folded into section 0.  Input: -theta (rad), output: the inertia-normalized
 * torque command (multiply by I = 77076 kg m^2 for N m), loop convention of eq. (7).
 */
#ifndef HSTTUNE_CLASSICAL_H
#define HSTTUNE_CLASSICAL_H

#define HSTTUNE_CLASSICAL_SECTIONS 4
#define HSTTUNE_CLASSICAL_SAMPLE_S 0.025

static const float hsttune_classical_sos[4][5] = {
    {278.027039f, -531.707031f, 253.686066f, -1f, 0f},  /* pid (pid) */
    {0.484460354f, -0.965732276f, 0.481627256f, -1.99964476f, 1f},  /* dipole1 (dipole) */
    {2.15320945f, -4.26758528f, 2.1251142f, -1.98926163f, 1f},  /* dipole2 (dipole) */
    {0.328006446f, 0.349527717f, 0.324875683f, -0.467132092f, 0.469541937f},  /* notch (so2) */
};

#endif /* HSTTUNE_CLASSICAL_H */
