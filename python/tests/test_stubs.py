"""The type stubs (microgrip/__init__.pyi) against the built module: every public name, every
vocabulary member and every record field the module has is in the stubs, and nothing the
stubs promise is missing from the module. Needs no daemon."""

import ast
import os
import unittest

import microgrip

STUB = os.path.join(os.path.dirname(microgrip.__file__), "__init__.pyi")


def stub_classes():
    """{class name: [names it declares (annotated or assigned or defined)]}, and top-level names."""
    with open(STUB) as f:
        tree = ast.parse(f.read())
    classes, top = {}, set()
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            names = []
            for b in node.body:
                if isinstance(b, ast.AnnAssign):
                    names.append(b.target.id)
                elif isinstance(b, ast.Assign):
                    names.extend(t.id for t in b.targets)
                elif isinstance(b, ast.FunctionDef):
                    names.append(b.name)
            classes[node.name] = names
            top.add(node.name)
        elif isinstance(node, ast.FunctionDef):
            top.add(node.name)
        elif isinstance(node, ast.AnnAssign):
            top.add(node.target.id)
    return classes, top


class TheStubs(unittest.TestCase):
    def test_every_public_name_is_typed(self):
        _, top = stub_classes()
        self.assertEqual(sorted(n for n in microgrip.__all__), sorted(n for n in top if not n.startswith("_")))

    def test_every_vocabulary_member_is_typed_with_its_code(self):
        classes, _ = stub_classes()
        with open(STUB) as f:
            tree = ast.parse(f.read())
        for node in tree.body:
            if isinstance(node, ast.ClassDef) and any(
                getattr(b, "id", None) == "_Vocabulary" for b in node.bases
            ):
                runtime = {m.name: m.value for m in getattr(microgrip, node.name)}
                typed = {
                    b.targets[0].id: b.value.value for b in node.body if isinstance(b, ast.Assign)
                }
                self.assertEqual(typed, runtime, node.name)

    def test_every_record_field_is_typed(self):
        classes, _ = stub_classes()
        for name, _, _, fields in microgrip.layout():
            if name not in ("State", "TelemetrySample", "ArmSample"):
                continue
            visible = {f for f, _, _, _ in fields if not f.startswith("_")}
            self.assertTrue(visible <= set(classes[name]), f"{name}: {visible - set(classes[name])}")

    def test_every_exception_is_a_client_error(self):
        for n in microgrip.__all__:
            v = getattr(microgrip, n)
            if isinstance(v, type) and issubclass(v, Exception):
                self.assertTrue(issubclass(v, microgrip.ClientError), n)

    def test_the_methods_have_docstrings(self):
        for cls in (microgrip.Gripper, microgrip.Telemetry):
            for n in dir(cls):
                if not n.startswith("_"):
                    self.assertTrue(getattr(cls, n).__doc__, f"{cls.__name__}.{n}")


if __name__ == "__main__":
    unittest.main()
