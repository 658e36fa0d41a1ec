"""The lowest layer: concepts every other layer shares and that depend on nothing of the
package (numpy, numba and the standard library only): geometry (projection, image box,
field of view, angle wrap), named layouts of the compiled kernels' parameter vectors, and the
field specs that validate the configs."""
