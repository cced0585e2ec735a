#!/usr/bin/env python3
"""Aggregate /proc/PID/smaps Rss by mapping kind: heap/anon, stack, /dev/shm (iceoryx2), files."""
import sys, re, collections
pid = sys.argv[1]
cats = collections.Counter(); counts = collections.Counter(); locked = 0
cur = None
for line in open(f"/proc/{pid}/smaps"):
    if re.match(r'^[0-9a-f]+-[0-9a-f]+ ', line):
        parts = line.split(None, 5)
        name = parts[5].strip() if len(parts) > 5 else ''
        if name.startswith('/dev/shm') or 'iox2' in name: cur = 'shm'
        elif name == '[heap]': cur = 'brk-heap'
        elif name.startswith('[stack'): cur = 'main-stack'
        elif name == '': cur = 'anon'
        elif name.startswith('['): cur = 'special'
        else: cur = 'file'
        counts[cur] += 1
    elif line.startswith('Rss:'):
        cats[cur] += int(line.split()[1])
    elif line.startswith('Locked:'):
        locked += int(line.split()[1])
st = {l.split(':')[0]: l.split(':')[1].strip() for l in open(f"/proc/{pid}/status")}
thr = st.get('Threads')
print(f"VmRSS {st['VmRSS']} RssAnon {st['RssAnon']} RssFile {st['RssFile']} RssShmem {st['RssShmem']} VmLck {st['VmLck']} threads {thr} | " +
      " ".join(f"{k}={cats[k]}kB/{counts[k]}maps" for k in sorted(counts)) + f" locked={locked}kB")
