#!/usr/bin/env python3
"""Writes a copy of a GLB with a directional light added (KHR_lights_punctual), for benches and
checks on files that bring no light of their own (Debian's 2CylinderEngine: baked without one,
every texel is 0 and a comparison of two bakes says nothing).
    python3 tests/bench/add_sun.py IN.glb OUT.glb [--intensity LUX] [--elevation DEG] [--azimuth DEG]"""
import argparse, json, math, struct

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument('source'), parser.add_argument('target')
parser.add_argument('--intensity', type=float, default=3.0, help='illuminance, lux (W/m^2 with lights.units=radiometric)')
parser.add_argument('--elevation', type=float, default=60.0, help='degrees above the horizon')
parser.add_argument('--azimuth', type=float, default=30.0, help='degrees about +Y')
args = parser.parse_args()

data = open(args.source, 'rb').read()
magic, version, _ = struct.unpack_from('<III', data, 0)
json_length, json_type = struct.unpack_from('<II', data, 12)
if magic != 0x46546C67 or json_type != 0x4E4F534A:
    raise SystemExit(f'{args.source}: not a GLB with a JSON chunk first')
gltf = json.loads(data[20:20 + json_length])
binary_chunks = data[20 + json_length:]

def about(axis, degrees):
    half = math.radians(degrees) / 2
    return [axis[0] * math.sin(half), axis[1] * math.sin(half), axis[2] * math.sin(half), math.cos(half)]

def product(a, b):  # the quaternion a * b, (x, y, z, w): rotation b, then a
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz]

# A glTF directional light shines along its node's -Z: tilt it down by the elevation, then turn it.
rotation = product(about([0, 1, 0], args.azimuth), about([1, 0, 0], -args.elevation))
if 'KHR_lights_punctual' not in gltf.setdefault('extensionsUsed', []):
    gltf['extensionsUsed'].append('KHR_lights_punctual')
lights = gltf.setdefault('extensions', {}).setdefault('KHR_lights_punctual', {}).setdefault('lights', [])
lights.append({'type': 'directional', 'intensity': args.intensity, 'color': [1, 1, 1], 'name': 'added sun'})
gltf.setdefault('nodes', []).append({'name': 'added sun', 'rotation': rotation,
                                     'extensions': {'KHR_lights_punctual': {'light': len(lights) - 1}}})
scene = gltf.get('scene', 0)
gltf['scenes'][scene].setdefault('nodes', []).append(len(gltf['nodes']) - 1)

text = json.dumps(gltf, separators=(',', ':')).encode()
text += b' ' * (-len(text) % 4)
with open(args.target, 'wb') as out:
    out.write(struct.pack('<III', magic, version, 12 + 8 + len(text) + len(binary_chunks)))
    out.write(struct.pack('<II', len(text), json_type) + text + binary_chunks)
