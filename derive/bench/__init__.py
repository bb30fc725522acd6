"""`make bench`: our generated kernels against every formulation of the generators a user would pick.

pipeline_access  the bench's only door into the generator's internals (kernels, lowering, printer, ...)
formulations     the trig-free q(p) from the attachment points, built once from the derivation; the
                 whole machine's product of exponentials (wrist axes, tool) and each rival's variants
rivals           CasADi (model, our IR, AD; the product of exponentials), SymPy's cse + ccode, lambdify;
                 ours without checks
lagrange         the dynamics by Lagrange's equations in CasADi (AD), from the geometry's [dynamics] data
symforce_rival   SymForce's C++ code generation (the Lagrangian too), run in a child process, with extern
                 "C" wrappers
harness          renders templates/bench/*.j2, builds every unit with the same flags, runs the timing
bounds           the operation micro-benchmark and each kernel's lower bound and critical path
objcount         divisions, square roots, flops, libm calls left in the object files
python_side      batches of 10^6 poses from Python, and the paper's 4001-step case study through C
report           the page (build/bench/results.md, docs/benchmarks.md) rendered from the results file
run              the whole run (and the whole-machine section on a wrist geometry, with the dynamics)
"""
