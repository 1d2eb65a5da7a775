"""Who signalled whom in a test run (not a test: it prints figures; issue 24, item 3).

    unshare -nm sh -c 'mount -t tmpfs tmpfs /dev/shm && ip link set lo up && exec "$@"' iso \\
        strace -f -q --seccomp-bpf -tt -s 300 \\
        -e trace=kill,tgkill,tkill,pidfd_send_signal,rt_sigqueueinfo,rt_tgsigqueueinfo,\\
wait4,waitid,clone,clone3,fork,vfork,execve,setsid,setpgid \\
        -e signal=SIGINT,SIGTERM,SIGKILL,SIGHUP -o trace .venv/bin/python -m pytest -q test/...
    python bench/signal_senders.py trace [--all]

Replays the trace's process tree (fork/clone, execve, setsid/setpgid, exits, reaps by
wait4/waitid, pid reuse) and judges every signal sent (kill, tgkill, tkill, ...) by its
target at that moment: a live child of the sender (or a zombie it has not reaped), a process
group whose leader is such a child, the sender itself, or else: STALE (a pid already reaped),
NON-CHILD (a live process of someone else), NOT-IN-TRACE (outside the traced tree). Also
every wait that reaped with pid -1 / P_ALL (it can take another thread's child, which makes
a later kill by that pid a stale one), every reap of a non-child, and every signal delivered
to a traced process by a sender outside the tree. Prints the flagged events, then one count
line per (signal, sender, target, verdict). --all prints every signal event.
"""
import argparse
import collections
from dataclasses import dataclass
import re

LINE = re.compile(r'^(\d+)\s+(\d\d:\d\d:\d\d\.\d+) (.*)$')
RESUMED = re.compile(r'<\.\.\. (\w+) resumed>(.*)')
DELIVERED = re.compile(r'--- (SIG\w+) \{si_signo=\w+, si_code=(\w+)(?:, si_pid=(\d+))?')
CLONE = re.compile(r'(clone3?|fork|vfork)\((.*)\) += (\d+)')
EXECVE = re.compile(r'execve\("[^"]*", \[(.*?)\]')
SETPGID = re.compile(r'setpgid\((\d+), (\d+)\) += 0')
WAIT = re.compile(r'(wait4|waitid)\((.*)\) += (\d+)')
SEND = re.compile(r'(kill|tkill|tgkill|pidfd_send_signal|rt_sigqueueinfo|rt_tgsigqueueinfo)'
                  r'\((.*)\) += (-?\d+)(.*)')
# Where the signal number is among each call's arguments (target first, except tkill's tid).
SIGNAL_ARGUMENT = {'kill': 1, 'tkill': 1, 'tgkill': 2, 'pidfd_send_signal': 1,
                   'rt_sigqueueinfo': 1, 'rt_tgsigqueueinfo': 2}


@dataclass
class Process:
    parent: int | None
    pgid: int | None
    command: str = '?'
    exited: str | None = None     # time of its last thread's exit; None while it runs
    reaped: str | None = None     # time a wait took it; None before
    provisional: bool = False     # seen before its fork returned in the parent (vfork)


class Tree:
    """The traced processes, replayed line by line."""

    def __init__(self):
        self.processes = {}
        self.group_of_thread = {}      # tid -> tgid
        self.dead_tids = set()
        self.unfinished = {}
        self.flagged = []
        self.events = []
        self.counts = collections.Counter()

    def name(self, pid):
        process = self.processes.get(pid)
        return process.command[:90] if process else 'not in the trace'

    def line(self, raw):
        match = LINE.match(raw.rstrip('\n'))
        if not match:
            return
        tid, time, rest = int(match.group(1)), match.group(2), match.group(3)
        if rest.endswith('<unfinished ...>'):
            self.unfinished[tid] = rest[:-len('<unfinished ...>')]
            return
        resumed = RESUMED.match(rest)
        if resumed:
            rest = self.unfinished.pop(tid, resumed.group(1) + '(') + resumed.group(2)
        if tid in self.dead_tids or tid not in self.group_of_thread:
            self.dead_tids.discard(tid)     # a new process (or thread) with a reused id
            first = not self.processes
            self.processes[tid] = Process(None, None, 'traced command' if first else '?',
                                          provisional=not first)
            self.group_of_thread[tid] = tid
        me = self.group_of_thread[tid]
        for handler in (self._exit, self._delivered, self._clone, self._execve,
                        self._session, self._wait, self._send):
            if handler(me, tid, time, rest):
                return

    def _exit(self, me, tid, time, rest):
        if not rest.startswith('+++'):
            return False
        if tid == me:
            self.processes[me].exited = time
        self.dead_tids.add(tid)
        return True

    def _delivered(self, me, tid, time, rest):
        match = DELIVERED.match(rest)
        if not match:
            return rest.startswith('---')
        signame, code, sender = match.group(1), match.group(2), match.group(3)
        sender = int(sender) if sender else None
        outside = sender is not None and sender not in self.processes
        self.counts[('delivered', signame, 'from outside the tree' if outside else '')] += 1
        event = (f'{time} {signame} delivered to {me} ({self.name(me)}), {code} from '
                 f'{sender} ({self.name(sender)})')
        self.events.append(event)
        if outside:
            self.flagged.append(event)
        return True

    def _clone(self, me, tid, time, rest):
        match = CLONE.match(rest)
        if not match:
            return False
        child, flags = int(match.group(3)), match.group(2)
        known = self.processes.get(child)
        if 'CLONE_THREAD' in flags:
            if known and known.provisional:
                del self.processes[child]
            self.group_of_thread[child] = me
            return True
        parent = self.processes[me].parent if 'CLONE_PARENT' in flags else me
        of_parent = self.processes.get(parent) or Process(None, None)
        if known and known.provisional:
            known.parent, known.provisional = parent, False
            known.pgid = known.pgid or of_parent.pgid or parent
            if known.command == '?':
                known.command = of_parent.command
        else:
            self.processes[child] = Process(parent, of_parent.pgid or parent,
                                            of_parent.command)
            self.group_of_thread[child] = child
            self.dead_tids.discard(child)
        return True

    def _execve(self, me, tid, time, rest):
        match = EXECVE.match(rest)
        if not match:
            return False
        if rest.rstrip().endswith('= 0'):
            words = re.findall(r'"([^"]*)"', match.group(1))
            self.processes[me].command = ' '.join(words)[:200]
        return True

    def _session(self, me, tid, time, rest):
        if rest.startswith('setsid('):
            if not rest.rstrip().endswith('= -1') and ' = -1 ' not in rest:
                self.processes[me].pgid = me
            return True
        match = SETPGID.match(rest)
        if match:
            pid = int(match.group(1)) or me
            if pid in self.processes:
                self.processes[pid].pgid = int(match.group(2)) or pid
        return rest.startswith('setpgid(')

    def _wait(self, me, tid, time, rest):
        match = WAIT.match(rest)
        if not match:
            return False
        call, arguments, returned = match.groups()
        if call == 'wait4':
            which, reaped = arguments.split(',')[0].strip(), int(returned)
        else:
            if 'WNOWAIT' in arguments:
                return True
            which = arguments.split(',')[0].strip()
            pid = re.search(r'si_pid=(\d+)', arguments)
            reaped = int(pid.group(1)) if pid else 0
        if reaped <= 0:
            return True
        self.counts[(call, 'reaped', '')] += 1
        process = self.processes.get(reaped)
        if process is None:
            self.flagged.append(f'{time} {me} ({self.name(me)}) reaped {reaped}, not in the '
                                'trace')
            return True
        if process.parent != me:
            self.flagged.append(f'{time} REAP-NONCHILD {me} ({self.name(me)}) reaped '
                                f'{reaped} ({self.name(reaped)}), child of {process.parent}')
        if which in ('-1', 'P_ALL'):
            self.counts[(call, 'reaped by pid -1', self.name(me)[:60])] += 1
            self.flagged.append(f'{time} WAIT-ANY {call}({which}) by {tid} of {me} '
                                f'({self.name(me)}) reaped {reaped} ({self.name(reaped)})')
        process.reaped = time
        return True

    def _send(self, me, tid, time, rest):
        match = SEND.match(rest)
        if not match:
            return False
        call, arguments, returned, error = match.groups()
        words = [word.strip() for word in arguments.split(',')]
        signame = words[SIGNAL_ARGUMENT[call]]
        try:
            target = int(words[0])
        except ValueError:
            target = None
        if call == 'tkill' and target is not None:
            target = self.group_of_thread.get(target, target)
        if signame == '0':
            return True
        verdict = self.verdict(me, call, target)
        self.counts[(signame, self.name(me)[:50], self.target_kind(target), verdict)] += 1
        event = (f'{time} {call} {signame} by {me} ({self.name(me)}) to {target} '
                 f'({self.name(target) if target and target > 0 else "group"}) = '
                 f'{returned}{error}: {verdict}')
        self.events.append(event)
        if verdict.split()[0] in ('STALE', 'NON-CHILD', 'NOT-IN-TRACE', 'GROUP?'):
            self.flagged.append(event)
        return True

    def target_kind(self, target):
        if target is None or target < -1:
            return 'a process group'
        return self.name(target)[:50]

    def verdict(self, me, call, target):
        if target is None:
            return 'pidfd (a live handle)'
        if target == me:
            return 'self'
        if target > 0:
            process = self.processes.get(target)
            if process is None:
                return 'NOT-IN-TRACE'
            if process.reaped:
                return f'STALE (reaped at {process.reaped})'
            if process.parent == me:
                return 'a zombie child (not reaped)' if process.exited else 'a live child'
            return f'NON-CHILD (child of {process.parent})'
        if target < -1:
            leader = self.processes.get(-target)
            if leader and leader.parent == me and not leader.reaped:
                return 'the group of a child not reaped'
            return f'GROUP? (leader {leader})'
        return f"GROUP? (target {target}: the sender's group or everyone)"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('trace')
    parser.add_argument('--all', action='store_true', help='print every signal event')
    args = parser.parse_args()
    tree = Tree()
    with open(args.trace, encoding='utf-8', errors='replace') as trace:
        for raw in trace:
            tree.line(raw)
    for event in tree.events if args.all else []:
        print(event)
    print(f'flagged ({len(tree.flagged)}):')
    for event in tree.flagged:
        print(' ', event)
    print('counts:')
    for key, count in sorted(tree.counts.items(), key=str):
        print(f'{count:6d}  ' + ' | '.join(str(part) for part in key if part))


if __name__ == '__main__':
    main()
