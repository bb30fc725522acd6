"""`make bench`: our generated kernels against the generators a user would pick instead.

rivals       CasADi's C code generator, SymPy's cse + ccode, lambdify, from the kernels' expressions
harness      renders tests/bench/*.c.j2, builds every generator's C with the same flags, runs the timing
objcount     divisions, square roots, libm calls left in the object files
python_side  batches of 10^6 poses from Python, and the paper's 4001-step case study through C
run          the whole run and its markdown table
"""
