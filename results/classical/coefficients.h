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
    {277.570679f, -531.599792f, 254.034973f, -1f, 0f},  /* pid (pid) */
    {0.464681596f, -0.926018536f, 0.461692244f, -1.99964476f, 1f},  /* dipole1 (dipole) */
    {2.24632025f, -4.44810867f, 2.2125268f, -1.98926163f, 1f},  /* dipole2 (dipole) */
    {0.327687919f, 0.349191487f, 0.324558496f, -0.467117965f, 0.468555868f},  /* notch (so2) */
};

#endif /* HSTTUNE_CLASSICAL_H */
