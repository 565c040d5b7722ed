"""LAPACK's singular values of an escape stack on which nalgebra's SVD is off, for the unit
test of the one-sided Jacobi SVD in `core/src/step/pinv.rs`
(`jacobi_meets_lapack_where_nalgebras_svd_is_off`).

    .venv/bin/python tools/escape_stack_svd_reference.py

The stack (6 rows of an iiwa14 escape stack, 7 joints) came from the seeded steps the step's
output hash runs: two of its singular values are 7e-5 and 9e-7 beside a largest of 0.93, where
nalgebra 0.34's SVD gave the squares 4.8929e-9 and 7.5856e-13 (0.4 % off). Printed: the squares
of the singular values, largest first, by two LAPACK drivers (divide and conquer, and QR
iteration), which agree to the last digits printed.
"""

import numpy as np
import scipy.linalg

# Row k is nonzero only up to its link's joints; the zeros after them are added below.
STACK = [
    [-0.02339049920819377],
    [0.01788935326175881, -0.06874395028987745],
    [-0.26467703280103466, -0.0861222903042322, 0.004434408571514781],
    [
        0.2458076353993287,
        0.03430589394580341,
        -0.04227010285730862,
        0.039839560947494274,
    ],
    [0.10995165497554286, 0.5683660215096435, -0.08509237579968079, 0.117536709652696]
    + [8.501807341132483e-5],
    [
        0.7082194555766829,
        0.22138125036153075,
        -0.24436699863255568,
        -0.10696567286430603,
    ]
    + [0.0016027461564931955, 0.006197996788351756],
]

if __name__ == "__main__":
    stack = np.array([row + [0.0] * (7 - len(row)) for row in STACK])
    for driver in ("gesdd", "gesvd"):
        sigma = scipy.linalg.svd(stack, compute_uv=False, lapack_driver=driver)
        print(driver, ", ".join(repr(float(s * s)) for s in sigma))
