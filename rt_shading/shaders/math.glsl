// Scalar math shared by the shaders: constants and inverse trigonometry accurate to about one
// float32 ulp on any GPU (GLSL leaves the precision of acos/atan to the implementation;
// llvmpipe's acos errs by ~1e-4 rad).

const float PI = 3.14159265358979323846;
const float INV_PI = 0.31830988618379067154;
const float INV_TWO_PI = 0.15915494309189533577;

// acos for x in [0, 1], accurate to about one float32 ulp on any GPU (GLSL leaves acos's
// precision to the implementation; llvmpipe's errs by ~1e-4 rad, which the spot ramp turns
// into a 25% error near the cutoff). Cephes' single-precision asin polynomial, with
// acos(x) = 2 asin(sqrt((1 - x) / 2)) for x > 0.5, where 1 - x is exact.
float asin_small(float x) {   // |x| <= 0.5
    float z = x * x;
    return ((((4.2163199048e-2 * z + 2.4181311049e-2) * z + 4.5470025998e-2) * z
             + 7.4953002686e-2) * z + 1.6666752422e-1) * z * x + x;
}
float acos_accurate(float x) {
    // one polynomial, its argument and result chosen by selects (the same values as
    // evaluating only the branch taken; llvmpipe would evaluate both)
    bool reduced = x > 0.5;
    float a = asin_small(reduced ? sqrt(0.5 * (1.0 - x)) : x);
    return reduced ? 2.0 * a : 0.5 * PI - a;
}

// acos for x in [-1, 1] (clamped), from acos_accurate: acos(-x) = pi - acos(x).
float acos_full(float x) {
    x = clamp(x, -1.0, 1.0);
    return x >= 0.0 ? acos_accurate(x) : PI - acos_accurate(-x);
}

// atan(x) for x in [0, 1]: Cephes' single-precision polynomial, with the argument reduced by
// atan(x) = pi/4 + atan((x - 1) / (x + 1)) above tan(pi/8).
float atan_unit(float x) {
    float offset = 0.0;
    if (x > 0.41421356237309504880) {
        offset = 0.25 * PI;
        x = (x - 1.0) / (x + 1.0);
    }
    float z = x * x;
    return offset + (((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z
                     - 3.33329491539e-1) * z * x + x;
}

// atan2(y, x) in (-pi, pi], accurate to a few ulp (the octant is fixed after atan_unit).
float atan2_accurate(float y, float x) {
    float ax = abs(x), ay = abs(y);
    float hi = max(ax, ay);
    if (hi == 0.0) return 0.0;
    float a = atan_unit(min(ax, ay) / hi);
    if (ay > ax) a = 0.5 * PI - a;
    if (x < 0.0) a = PI - a;
    return y < 0.0 ? -a : a;
}
