/* Portable elementary functions for the native controller.
 *
 * The controller's only transcendental function is tanh (the network's sigmoid units).
 * Each platform's libm computes it differently in the last bit (glibc even picks an FMA
 * variant by CPU at run time; msvcrt under wine differs on about 10 % of arguments), and an
 * adaptive closed loop amplifies one ulp to 1e-8 within a few thousand samples.  hs_tanh is
 * written with +, -, *, / and exact scaling by powers of two only, so with the library's
 * -ffp-contract=off it gives the same bits on every platform and CPU.  Accuracy: within
 * 4 ulp of glibc's tanh (measured 3 ulp at most over 10^5 arguments; equal on 99.95 %).
 */
#ifndef HS_MATH_H
#define HS_MATH_H

double hs_tanh(double x);

#endif
