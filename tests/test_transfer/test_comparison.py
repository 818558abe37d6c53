"""projects.paver.transfer.comparison and report: one comparison, one
formatter, one table printer."""
import re
from collections import OrderedDict

import torch

from projects.paver.transfer.comparison import (compare, group_table,
                                                has_problems, non_finite)
from projects.paver.transfer.report import format_problems, format_table


def test_compare_kinds_and_orders():
    expected = OrderedDict([('a', (2, )), ('b', (3, )), ('c', (4, ))])
    found = OrderedDict([('z', (1, )), ('c', (5, )), ('a', [2])])
    out = compare(found, expected)
    assert out == dict(
        missing=[('b', (3, ))],
        unexpected=[('z', (1, ))],
        mismatched=[('c', ((5, ), (4, )))],
        matched=[('a', (2, ))])
    assert has_problems(out)
    assert not has_problems(compare(expected, expected))


def test_non_finite_counts_and_skips_integers():
    t = torch.zeros(4)
    t[0], t[1] = float('nan'), float('-inf')
    big = torch.full((2, ), 3e38)  # the sum overflows, the values do not
    out = non_finite(dict(t=t, i=torch.ones(3, dtype=torch.long), big=big))
    assert out == [('t', '1 NaN, 1 inf of 4 values')]


def test_format_problems_default_and_custom_labels():
    problems = dict(
        missing=[('m', (2, 3))],
        unexpected=[],
        mismatched=[(f'k{i}', ((1, ), (2, ))) for i in range(3)],
        non_finite=[('n', '1 NaN, 0 inf of 4 values')])
    text = format_problems(problems, limit=2)
    assert text.splitlines() == [
        '1 missing key(s):', '  m: shape [2, 3]', '3 mismatched key(s):',
        '  k0: shape [1], expected [2]', '  k1: shape [1], expected [2]',
        '  ... and 1 more', '1 non-finite key(s):',
        '  n: 1 NaN, 0 inf of 4 values'
    ]
    text = format_problems(
        problems,
        titles=dict(mismatched='differ'),
        found='checkpoint',
        expected='model',
        shape_prefix='')
    assert text.splitlines()[:2] == [
        'differ:', '  k0: checkpoint [1], model [2]'
    ]
    assert 'missing' not in text  # kinds without a title are left out


def test_group_table_and_its_ascii_table():
    table = group_table([('img_neck.x', (256, 3)), ('img_neck.y', (2, )),
                         ('pts_bbox_head.transformer.cams_embeds', (6, 4)),
                         ('paver_head.z', (10, ))])
    # Every group has a row, in schema order; 'other' only when used.
    assert list(table) == [
        'img_backbone', 'img_neck', 'bev_embedding', 'positional_encoding',
        'level_embeds', 'cams_embeds', 'can_bus_mlp', 'encoder', 'other'
    ]
    assert (table['img_neck'], table['cams_embeds'],
            table['other']) == ((2, 770), (1, 24), (1, 10))
    assert table['encoder'] == (0, 0)
    assert 'other' not in group_table([('img_neck.x', (1, ))])
    table = OrderedDict(
        (g, table[g]) for g in ('img_neck', 'cams_embeds', 'other'))
    text = format_table(table)
    lines = text.splitlines()
    assert re.fullmatch(r'\| group\s+\| tensors \| parameters \|', lines[1])
    assert re.fullmatch(r'\| img_neck\s+\|\s+2 \|\s+770 \|', lines[3])
    assert re.fullmatch(r'\| total\s+\|\s+4 \|\s+804 \|', lines[-2])
    assert lines[-3].startswith('+-')  # the total row sits under a rule
