/* common/math.h's clr_sincos_turn (sin and cos of an angle given in turns) on inputs
 * u[i], and, as the negative control, the formulation it replaced: sin and cos of
 * CLR_TWO_PI * u, whose product rounds before the argument reduction. Row i of out:
 * (sin, cos) of the helper, then (sin, cos) of the old formulation. */
#include "common/math.h"

__kernel void turn_probe(__global const float* u, __global float* out)
{
    uint i = get_global_id(0);
    float x = u[i], c;
    float s = clr_sincos_turn(x, &c);
    float p = CLR_TWO_PI * x;
    out[4 * i + 0] = s;
    out[4 * i + 1] = c;
    out[4 * i + 2] = sin(p);
    out[4 * i + 3] = cos(p);
}
