#!/usr/bin/env python3
"""Profile of JIT code for tests/bench/jit_profile/run.sh: perf's samples (perf script output:
ip and dso per line) against the code dumps jit_dump.c wrote. Prints each dump's share of all
samples, then for the hottest dump its instructions by kind and its hottest instructions, and
writes that dump's disassembly annotated with sample counts to DIR/hottest.annotated."""
import collections, glob, os, re, subprocess, sys

directory, samples_file = sys.argv[1], sys.argv[2]
dumps = []
for path in glob.glob(os.path.join(directory, '*.bin')):
    start, end = os.path.basename(path)[:-4].split('-')
    dumps.append((int(start, 16), int(end, 16), path))
per_ip, per_dump, total = collections.Counter(), collections.Counter(), 0
for line in open(samples_file):
    fields = line.split()
    if not fields:
        continue
    total += 1
    ip = int(fields[0], 16)
    for start, end, path in dumps:
        if start <= ip < end:
            per_ip[ip] += 1
            per_dump[path] += 1
            break
print(f'{total} samples; in dumped JIT code:')
for path, count in per_dump.most_common():
    print(f'  {count / total * 100:5.1f}%  {os.path.basename(path)}')
if not per_dump:
    sys.exit('no samples fell in the dumps (was the delay shorter than the run?)')
hottest = per_dump.most_common(1)[0][0]
start = int(os.path.basename(hottest).split('-')[0], 16)
listing = subprocess.run(['objdump', '-D', '-b', 'binary', '-m', 'i386:x86-64', f'--adjust-vma={start:#x}', hottest],
                         capture_output=True, text=True, check=True).stdout.splitlines()
rows = []
for line in listing:
    m = re.match(r'\s*([0-9a-f]+):\s+(?:[0-9a-f]{2} )+\s*(.*)', line)
    if m:
        rows.append((per_ip.get(int(m.group(1), 16), 0), line, m.group(2).strip()))

def kind(text):
    if 'rsp' in text and 'mov' in text: return 'stack spills and reloads'
    if re.match(r'(v?pbroadcast|vpinsr|vpextr|vmovd|vmovq|vextract|vinsert)', text): return 'lane inserts, extracts, broadcasts'
    if re.match(r'(k\w+|vpmovm2|vpmov\w*2m|vptestm)', text): return 'mask registers'
    if re.match(r'(j\w+|cmp|test|inc|and |add |sub |mov |shl|sar|lea|movslq|xor |lock)', text): return 'scalar and branch'
    if re.match(r'v(div|sqrt|rsqrt)', text): return 'divisions and square roots'
    if text.startswith('v'): return 'vector arithmetic and moves'
    return 'other'

in_hottest = sum(count for count, _, _ in rows)
by_kind = collections.Counter()
for count, _, text in rows:
    by_kind[kind(text)] += count
print(f'\n{os.path.basename(hottest)}, {in_hottest} samples, by instruction kind:')
for name, count in by_kind.most_common():
    print(f'  {count / in_hottest * 100:5.1f}%  {name}')
print('\nhottest instructions (a sample lands on the instruction after a slow one):')
for count, line, _ in sorted(rows, key=lambda r: -r[0])[:15]:
    print(f'  {count:6d} {line.strip()}')
with open(os.path.join(directory, 'hottest.annotated'), 'w') as out:
    out.write('\n'.join(f'{count:6d} {line}' for count, line, _ in rows) + '\n')
