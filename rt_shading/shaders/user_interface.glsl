// Helpers the suite puts in front of every user shader (docs/own-shaders.md). Every name
// starts with rt_ / RT_, so none clashes with the user's (a user's own PI is fine).
// GLSL leaves the precision of acos to the implementation (llvmpipe's errs by ~1e-4 rad, a
// 25 % error of the spot ramp near its cutoff): rt_acos is accurate to about one float32 ulp
// (Cephes' single-precision asin polynomial, as shaders/math.glsl's acos_full).
const float RT_PI = 3.14159265358979323846;
float rt_asin_small(float x) {   // |x| <= 0.5
    float z = x * x;
    return ((((4.2163199048e-2 * z + 2.4181311049e-2) * z + 4.5470025998e-2) * z
             + 7.4953002686e-2) * z + 1.6666752422e-1) * z * x + x;
}
float rt_acos(float x) {
    x = clamp(x, -1.0, 1.0);
    float a = abs(x);
    float r = a > 0.5 ? 2.0 * rt_asin_small(sqrt(0.5 * (1.0 - a))) : 0.5 * RT_PI - rt_asin_small(a);
    return x >= 0.0 ? r : RT_PI - r;
}
