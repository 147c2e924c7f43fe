#!/usr/bin/env python3
"""Writes the intruder (a closed cylinder: bottom disc, side, top disc; 64 segments) as an ASCII STL
for benches/liggghts/in.job_window.  intruder_stl.py BOTTOM_Z RADIUS LENGTH OUT"""
import sys, math
z0, r, length, out = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
n = 64
tri = []
pts = [(r*math.cos(2*math.pi*k/n), r*math.sin(2*math.pi*k/n)) for k in range(n)]
z1 = z0 + length
for k in range(n):
    (x0, y0), (x1, y1) = pts[k], pts[(k+1) % n]
    tri.append(((0, 0, z0), (x1, y1, z0), (x0, y0, z0)))          # bottom, normal -z
    tri.append(((0, 0, z1), (x0, y0, z1), (x1, y1, z1)))          # top, normal +z
    tri.append(((x0, y0, z0), (x1, y1, z0), (x1, y1, z1)))        # side
    tri.append(((x0, y0, z0), (x1, y1, z1), (x0, y0, z1)))
with open(out, 'w') as f:
    f.write('solid intruder\n')
    for a, b, c in tri:
        u = [b[i]-a[i] for i in range(3)]; v = [c[i]-a[i] for i in range(3)]
        nx, ny, nz = u[1]*v[2]-u[2]*v[1], u[2]*v[0]-u[0]*v[2], u[0]*v[1]-u[1]*v[0]
        l = math.sqrt(nx*nx+ny*ny+nz*nz)
        f.write(f' facet normal {nx/l:e} {ny/l:e} {nz/l:e}\n  outer loop\n')
        for p in (a, b, c):
            f.write(f'   vertex {p[0]:.9e} {p[1]:.9e} {p[2]:.9e}\n')
        f.write('  endloop\n endfacet\n')
    f.write('endsolid intruder\n')
