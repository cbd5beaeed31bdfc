/* hsttune: K(z) of design 'sp-inverse-response' as flown: 1 second-order
 * sections in cascade, sample time 0.1 s, computational delay 0 s,
 * matched mapping, derivative 'backward', float32 coefficients as stored.
 * Section i: y = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2) u; the gain
 * is folded into section 0.  Input: -theta (rad), output: the inertia-normalized
 * torque command (multiply by I = 77076 kg m^2 for N m), loop convention of eq. (7).
 */
#ifndef HSTTUNE_SP_INVERSE_RESPONSE_H
#define HSTTUNE_SP_INVERSE_RESPONSE_H

#define HSTTUNE_SP_INVERSE_RESPONSE_SECTIONS 1
#define HSTTUNE_SP_INVERSE_RESPONSE_SAMPLE_S 0.1

static const float hsttune_sp_inverse_response_sos[1][5] = {
    {0.75005281f, -0.741088688f, 0f, -1f, 0f},  /* pi (pid) */
};

#endif /* HSTTUNE_SP_INVERSE_RESPONSE_H */
