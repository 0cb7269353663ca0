#!/usr/bin/env python3
"""Writes the binary files of the malformed-input corpus (run from this
folder; the outputs are checked in, this script documents them)."""
import struct

def ply_header(fmt, nv, nf, extra=""):
    return (f"ply\nformat {fmt} 1.0\nelement vertex {nv}\nproperty float x\n"
            f"property float y\nproperty float z\n{extra}element face {nf}\n"
            f"property list uchar int vertex_indices\nend_header\n").encode()

TRI = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
FACES = [(0, 1, 2), (0, 1, 3), (1, 2, 3), (0, 2, 3)]

def ply_le(verts=TRI, faces=FACES, nv=None, nf=None, fmt="binary_little_endian", e="<"):
    b = ply_header(fmt, len(verts) if nv is None else nv, len(faces) if nf is None else nf)
    for v in verts:
        b += struct.pack(e + "3f", *v)
    for f in faces:
        b += struct.pack(e + "B", len(f)) + struct.pack(e + f"{len(f)}i", *f)
    return b

def write(name, data):
    with open(name, "wb") as f:
        f.write(data)

write("ply_index_out_of_range.ply", ply_le(faces=FACES[:2] + [(1, 2, 4)] + FACES[3:]))
write("ply_be_index_negative.ply", ply_le(faces=FACES[:3] + [(0, -1, 2)],
                                          fmt="binary_big_endian", e=">"))
write("ply_nan.ply", ply_le(verts=TRI[:2] + [(0, float("nan"), 0)] + TRI[3:]))
write("ply_truncated.ply", ply_le()[:-7])              # cut inside face 3
write("ply_truncated_vertices.ply", ply_le()[:len(ply_header("binary_little_endian", 4, 4)) + 30])
write("ply_extra_data.ply", ply_le() + b"\0\0\0\0")
write("ply_count_absurd.ply", ply_le(nv=10**12))       # beyond INT32_MAX
write("ply_count_absurd_small.ply", ply_le(nv=100000000))  # fits int32, not the file
write("ply_two_vertex_face.ply", ply_le(faces=FACES[:2] + [(1, 2)] + FACES[3:]))
write("ply_zero_faces_bin.ply", ply_le(faces=[]))

def stl(tris, count=None, header=b"binary"):
    b = header.ljust(80, b" ") + struct.pack("<I", len(tris) if count is None else count)
    for t in tris:
        b += struct.pack("<3f", 0, 0, 1) + struct.pack("<9f", *t) + b"\0\0"
    return b

T2 = [(0, 0, 0, 1, 0, 0, 0, 1, 0), (1, 0, 0, 1, 1, 0, 0, 1, 0), (0, 0, 0, 0, 1, 0, 0, 0, 1)]
write("stl_truncated.stl", stl(T2)[:-20])                 # cut inside triangle 2
write("stl_solid_truncated.stl", stl(T2, header=b"solid x")[:-20])
write("stl_count_mismatch.stl", stl(T2) + b"\0" * 10)    # bytes beyond 84 + 50 n
write("stl_count_absurd.stl", stl(T2, count=1000000000))
write("stl_inf.stl", stl(T2[:1] + [(1, 0, 0, float("inf"), 1, 0, 0, 1, 0)] + T2[2:]))
write("stl_zero_triangles.stl", stl([]))
