"""Counts of a cosmic-ray session, per source file and in all.

Reads the session databases that ``tools/mutation_test.sh`` filled (one
or several, e.g. one per source file; a file in two sessions is counted
twice) and prints, per file: mutants run (operators left out by
``tools/mutation/operators.toml`` not counted; ``pending``: not run yet;
``not sampled``: left out by ``tools/mutation/sample.py``),
killed (a test failed),
timed out (counted as killed, shown apart), survived, listed as equivalent
(``tools/mutation/equivalent.md``), incompetent (the mutant did not
import), and the score ``killed / (run - equivalent)``. Writes every
survivor not listed as equivalent with its diff to ``--survivors``.

    python tools/mutation/summary.py SESSION.sqlite [SESSION.sqlite...] \
        [--equivalent tools/mutation/equivalent.md] [--survivors FILE]
"""
import argparse
import collections
import re
from typing import Dict, List, Set, Tuple

from cosmic_ray.work_db import WorkDB, use_db
from cosmic_ray.work_item import TestOutcome, WorkerOutcome

#: One entry of equivalent.md:
#: ``- `FILE` `FUNCTION` `OPERATOR` `MUTATED LINE`: why``.
ENTRY = re.compile(r'^- `([^`]+)` `([^`]+)` `([^`]+)` `(.+?)`: (.+)$')


def read_equivalents(path: str) -> Set[Tuple[str, str, str, str]]:
    """``(file, function, operator, mutated line stripped)`` of every
    listed mutant."""
    out = set()
    with open(path, encoding='utf-8') as f:
        for line in f:
            m = ENTRY.match(line.strip())
            if m:
                out.add(tuple(m.group(i).strip() for i in range(1, 5)))
    return out


def mutated_line(diff: str) -> str:
    """The first added line of a unified diff, stripped (``''``: none)."""
    for line in diff.splitlines():
        if line.startswith('+') and not line.startswith('+++'):
            return line[1:].strip()
    return ''


def _read(sessions: List[str]) -> Tuple[list, list]:
    """The (item, result) pairs run and the items pending, of all
    ``sessions``."""
    done, waiting = [], []
    for session in sessions:
        with use_db(session, WorkDB.Mode.open) as db:
            done.extend(db.completed_work_items)
            waiting.extend(db.pending_work_items)
    return done, waiting


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('sessions', nargs='+', metavar='session')
    parser.add_argument('--equivalent', default='')
    parser.add_argument('--survivors', default='')
    args = parser.parse_args()
    equivalent = read_equivalents(
        args.equivalent) if args.equivalent else set()
    counts: Dict[str, collections.Counter] = collections.defaultdict(
        collections.Counter)
    survivors: List[str] = []
    done, waiting = _read(args.sessions)
    for item, result in done:
        mutation = item.mutations[0]
        c = counts[str(mutation.module_path)]
        if result.worker_outcome == WorkerOutcome.SKIPPED:
            # Operators left out: not counted; sampled out: counted.
            c['not sampled'] += result.output == 'Not sampled'
            continue
        c['run'] += 1
        if result.worker_outcome == WorkerOutcome.NO_TEST:
            c['no test'] += 1
        elif result.test_outcome == TestOutcome.INCOMPETENT:
            c['incompetent'] += 1
        elif result.test_outcome == TestOutcome.KILLED:
            c['killed'] += 1
            c['timed out'] += (result.output or '').strip() == 'timeout'
        else:
            key = (str(mutation.module_path), str(mutation.definition_name),
                   mutation.operator_name, mutated_line(result.diff or ''))
            if key in equivalent:
                c['equivalent'] += 1
            else:
                c['survived'] += 1
                survivors.append(
                    f'{mutation.module_path}:{mutation.start_pos[0]} '
                    f'{mutation.definition_name} '
                    f'{mutation.operator_name} '
                    f'(occurrence {mutation.occurrence})\n'
                    f'{result.diff}\n')
    for item in waiting:
        counts[str(item.mutations[0].module_path)]['pending'] += 1
    cols = ('run', 'killed', 'timed out', 'survived', 'equivalent',
            'incompetent', 'pending', 'not sampled')
    print(f"{'file':44s} " + ' '.join(f'{c:>10s}'
                                      for c in cols) + '     score')
    total = collections.Counter()
    for path in sorted(counts):
        total.update(counts[path])
        _row(path, counts[path], cols)
    _row('all', total, cols)
    if waiting:
        print(f'{len(waiting)} mutants not run yet (session unfinished)')
    if args.survivors:
        with open(args.survivors, 'w', encoding='utf-8') as f:
            f.write('\n'.join(survivors))
        print(f'{len(survivors)} survivors with their diffs: '
              f'{args.survivors}')


def _row(name: str, c: collections.Counter, cols: Tuple[str, ...]) -> None:
    # Incompetent mutants (do not import or run) count as killed: the
    # suite fails on them.
    scored = c['run'] - c['equivalent'] - c['no test']
    killed = c['killed'] + c['incompetent']
    score = f'{100.0 * killed / scored:6.1f} %' if scored else '     -'
    print(f'{name:44s} ' + ' '.join(f'{c[k]:10d}'
                                    for k in cols) + f'  {score}')


if __name__ == '__main__':
    main()
