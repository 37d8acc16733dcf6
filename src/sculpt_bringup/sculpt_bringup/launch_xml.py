"""The part of ROS 2 launch XML that our launch files use, read without ROS, so that `bringup`
starts what `ros2 launch` would start from the same file.

Tags: ``launch``; ``arg`` (a declaration: name, default, description; inside ``include``: name,
value); ``let``; ``set_env``; ``group`` (scoped unless scoped="false"); ``include`` (file, arg
children); ``node`` (pkg, exec, name, output, args, respawn, respawn_delay, on_exit="shutdown"; ``param``
children: from=FILE, or name + value). ``if`` / ``unless`` on any of them. Substitutions, nested: ``$(var NAME)``,
``$(env NAME [DEFAULT])``, ``$(find-pkg-share PKG)``. As in ros2 launch, an arg given on the
command line or by an include wins over the declared default, include arguments stay set after
the include (wrap it in a group to scope them), and the last set_env before a node is what it
gets. An include that cannot run here (not launch XML, or its package is not installed) is
returned as a SkippedInclude; an unknown tag, attribute or substitution is an error naming the
file and line.
"""
from __future__ import annotations

import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping
from xml.parsers import expat

from sculpt_core.paths import PackageNotFound, package_share


class LaunchFileError(ValueError):
    pass


@dataclass(frozen=True)
class NodeLaunch:
    package: str
    executable: str
    name: str | None
    arguments: tuple[str, ...]          # args=: before --ros-args
    parameters: tuple                   # in order: a parameters file (str) or (name, value)
    environment: Mapping[str, str]      # what set_env set before this node
    source: str                         # file:line
    respawn: bool = False               # started again whenever it exits (not at shutdown)
    respawn_delay: float = 0.0          # s between the exit and the new start
    shutdown_on_exit: bool = False      # on_exit="shutdown": its exit stops the whole launch

    def ros_arguments(self) -> list[str]:
        """The node's ROS arguments as launch_ros passes them (name remap, parameters)."""
        argv = ["--ros-args"]
        if self.name:
            argv += ["-r", f"__node:={self.name}"]
        for parameter in self.parameters:
            if isinstance(parameter, str):
                argv += ["--params-file", parameter]
            else:
                argv += ["-p", f"{parameter[0]}:={parameter[1]}"]
        return argv


@dataclass(frozen=True)
class SkippedInclude:
    file: str
    reason: str
    arguments: tuple[tuple[str, str], ...]
    source: str
    package: str | None = None          # when the file is $(find-pkg-share PKG)/launch/NAME

    def command(self) -> str:
        """The ros2 launch command line that starts what was skipped."""
        where = (f"{self.package} {Path(self.file).name}" if self.package
                 else shlex.quote(self.file))
        return " ".join([f"ros2 launch {where}"] +
                        [shlex.quote(f"{name}:={value}") for name, value in self.arguments])


@dataclass
class LaunchPlan:
    nodes: list[NodeLaunch] = field(default_factory=list)
    skipped: list[SkippedInclude] = field(default_factory=list)
    variables: dict[str, str] = field(default_factory=dict)     # args and lets, at the end
    declared: set[str] = field(default_factory=set)             # every arg the files declare


def read_launch(path, arguments: Mapping[str, str] | None = None,
                environment: Mapping[str, str] | None = None,
                find_package_share: Callable[[str], Path] = package_share) -> LaunchPlan:
    """The nodes a launch file starts and the includes it cannot run, given the command line's
    ``name:=value`` arguments and the environment $(env) reads."""
    reader = _Reader(dict(environment or {}), find_package_share)
    scope = _Scope(dict(arguments or {}), {})
    reader.read_file(Path(path), scope)
    unknown = sorted(set(arguments or {}) - reader.plan.declared)
    if unknown:
        raise LaunchFileError(f"{path}: unknown launch argument(s) {', '.join(unknown)}; "
                              f"declared: {', '.join(sorted(reader.plan.declared))}")
    reader.plan.variables = scope.variables
    return reader.plan


# ---- XML with line numbers -------------------------------------------------------------------

@dataclass
class _Element:
    tag: str
    attrs: dict
    line: int
    children: list = field(default_factory=list)


def _parse_xml(path: Path) -> _Element:
    parser = expat.ParserCreate()
    stack: list[_Element] = []
    roots: list[_Element] = []

    def start(tag, attrs):
        element = _Element(tag, attrs, parser.CurrentLineNumber)
        (stack[-1].children if stack else roots).append(element)
        stack.append(element)

    parser.StartElementHandler = start
    parser.EndElementHandler = lambda tag: stack.pop()
    try:
        parser.Parse(path.read_bytes(), True)
    except expat.ExpatError as exc:
        raise LaunchFileError(f"{path}:{exc.lineno}: {expat.errors.messages[exc.code]}") \
            from None
    return roots[0]


# ---- substitutions ---------------------------------------------------------------------------

@dataclass
class _Sub:
    name: str
    args: list          # each a list of parts (str | _Sub)


_IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9_-]*")


def _parse_template(text: str) -> list:
    return _parse_parts(text, 0, stop="")[0]


def _parse_parts(text: str, i: int, stop: str) -> tuple[list, int]:
    """Literal text and substitutions from i up to a character in stop (not consumed)."""
    parts: list = []
    literal = []
    while i < len(text) and text[i] not in stop:
        if text.startswith("$(", i):
            if literal:
                parts.append("".join(literal))
                literal = []
            sub, i = _parse_substitution(text, i + 2)
            parts.append(sub)
        elif stop == " )" and text[i] in "'\"" and not literal and not parts:   # argument
            quote = text[i]
            quoted, i = _parse_parts(text, i + 1, stop=quote)
            if i >= len(text):
                raise ValueError(f"unterminated {quote} in {text!r}")
            parts.extend(quoted)
            i += 1
        else:
            literal.append(text[i])
            i += 1
    if literal:
        parts.append("".join(literal))
    return parts, i


def _parse_substitution(text: str, i: int) -> tuple[_Sub, int]:
    match = _IDENTIFIER.match(text, i)
    if not match:
        raise ValueError(f"a substitution name must follow '$(' in {text!r}")
    sub, i = _Sub(match.group(), []), match.end()
    while i < len(text) and text[i] == " ":
        arg, i = _parse_parts(text, i + 1, stop=" )")
        sub.args.append(arg)
    if i >= len(text) or text[i] != ")":
        raise ValueError(f"unterminated $({sub.name} ...) in {text!r}")
    return sub, i + 1


# ---- evaluation ------------------------------------------------------------------------------

@dataclass
class _Scope:
    variables: dict
    environment: dict           # set_env so far

    def copy(self) -> "_Scope":
        return _Scope(dict(self.variables), dict(self.environment))


class _PackageMissing(Exception):
    def __init__(self, package: str):
        super().__init__(package)
        self.package = package


# tag -> (attributes, required attributes); every action also takes if / unless
_ACTIONS = {
    "arg": ({"name", "default", "description"}, {"name"}),
    "let": ({"name", "value"}, {"name", "value"}),
    "set_env": ({"name", "value"}, {"name", "value"}),
    "group": ({"scoped"}, set()),
    "include": ({"file"}, {"file"}),
    "node": ({"pkg", "exec", "name", "output", "args", "respawn", "respawn_delay", "on_exit"},
             {"pkg", "exec"}),
}
_CONDITIONS = {"if", "unless"}
# the children of the actions that are not groups: parent tag -> {tag: (attributes, required)}
_CHILDREN = {
    "include": {"arg": ({"name", "value"}, {"name", "value"})},
    "node": {"param": ({"name", "value", "from"}, set())},
}


class _Reader:
    def __init__(self, environment: dict, find_package_share):
        self.base_environment = environment
        self.find_package_share = find_package_share
        self.plan = LaunchPlan()
        self.files: list[Path] = []

    def read_file(self, path: Path, scope: _Scope) -> None:
        if len(self.files) > 16:
            raise LaunchFileError(f"{path}: includes nested deeper than 16 files")
        root = _parse_xml(path)
        self.files.append(path)
        try:
            if root.tag != "launch":
                self._fail(root, f"the root element must be <launch>, not <{root.tag}>")
            self._check_attrs(root, {"version"})
            self._collect_declarations(root)
            self._check_structure(root.children)
            self._actions(root.children, scope)
        finally:
            self.files.pop()

    # -- helpers

    def _where(self, element: _Element) -> str:
        return f"{self.files[-1]}:{element.line}"

    def _fail(self, element: _Element, message: str):
        raise LaunchFileError(f"{self._where(element)}: {message}")

    def _check_attrs(self, element: _Element, allowed: set, required: set = frozenset()):
        unknown = sorted(set(element.attrs) - allowed)
        if unknown:
            self._fail(element, f"<{element.tag}> does not take {', '.join(unknown)} "
                                f"(bringup reads: {', '.join(sorted(allowed))})")
        for name in sorted(required - set(element.attrs)):
            self._fail(element, f"<{element.tag}> needs a {name} attribute")

    def _collect_declarations(self, element: _Element) -> None:
        for child in element.children:
            if child.tag == "arg" and element.tag != "include" and "name" in child.attrs:
                self.plan.declared.add(child.attrs["name"])
            self._collect_declarations(child)

    def _value(self, element: _Element, attr: str, scope: _Scope) -> str:
        try:
            return self._evaluate(_parse_template(element.attrs[attr]), scope)
        except _PackageMissing as exc:
            self._fail(element, f"package {exc.package!r} not found "
                                f"({attr}={element.attrs[attr]!r})")
        except ValueError as exc:
            self._fail(element, f"{attr}={element.attrs[attr]!r}: {exc}")

    def _evaluate(self, parts: list, scope: _Scope) -> str:
        return "".join(p if isinstance(p, str) else self._apply(p, scope) for p in parts)

    def _apply(self, sub: _Sub, scope: _Scope) -> str:
        def arity(*counts):
            if len(sub.args) not in counts:
                raise ValueError(f"$({sub.name}) takes {' or '.join(map(str, counts))} "
                                 f"argument(s), got {len(sub.args)}")
        if sub.name == "var":
            arity(1)
            name = self._evaluate(sub.args[0], scope)
            if name not in scope.variables:
                raise ValueError(f"launch argument {name!r} is not set here")
            return scope.variables[name]
        if sub.name == "env":
            arity(1, 2)
            name = self._evaluate(sub.args[0], scope)
            value = scope.environment.get(name, self.base_environment.get(name))
            if value is not None:
                return value
            if len(sub.args) == 2:       # evaluated only when needed, like launch's
                return self._evaluate(sub.args[1], scope)
            raise ValueError(f"environment variable {name!r} is not set")
        if sub.name == "find-pkg-share":
            arity(1)
            package = self._evaluate(sub.args[0], scope)
            try:
                return str(self.find_package_share(package))
            except PackageNotFound:
                raise _PackageMissing(package) from None
        raise ValueError(f"bringup does not know the substitution $({sub.name})")

    def _condition(self, element: _Element, scope: _Scope) -> bool:
        for attr, wanted in (("if", True), ("unless", False)):
            if attr in element.attrs:
                value = self._value(element, attr, scope).strip().lower()
                if value not in ("true", "false", "1", "0"):
                    self._fail(element, f"{attr}={value!r}: a condition is true, false, 1 or 0")
                if (value in ("true", "1")) != wanted:
                    return False
        return True

    def _boolean(self, element: _Element, attr: str, scope: _Scope) -> bool:
        if attr not in element.attrs:
            return False
        value = self._value(element, attr, scope).strip().lower()
        if value not in ("true", "false", "1", "0"):
            self._fail(element, f"{attr}={value!r}: true, false, 1 or 0")
        return value in ("true", "1")

    # -- actions

    def _check_structure(self, elements: list) -> None:
        """Tags and attributes of the whole file, also inside groups whose condition is false
        (as ros2 launch parses everything before it runs anything)."""
        for element in elements:
            if element.tag not in _ACTIONS:
                self._fail(element, f"bringup does not know <{element.tag}> "
                                    f"(it reads: {', '.join(sorted(_ACTIONS))})")
            attributes, required = _ACTIONS[element.tag]
            self._check_attrs(element, attributes | _CONDITIONS, required)
            if element.tag == "group":
                self._check_structure(element.children)
                continue
            children = _CHILDREN.get(element.tag, {})
            for child in element.children:
                if child.tag not in children:
                    self._fail(child, f"bringup does not know <{child.tag}> "
                                      f"inside <{element.tag}>")
                self._check_attrs(child, *children[child.tag])

    def _actions(self, elements: list, scope: _Scope) -> None:
        for element in elements:
            if self._condition(element, scope):
                getattr(self, "_" + element.tag)(element, scope)

    def _arg(self, element: _Element, scope: _Scope) -> None:
        name = element.attrs["name"]
        if name in scope.variables:
            return
        if "default" not in element.attrs:
            description = element.attrs.get("description", "")
            self._fail(element, f"launch argument {name!r} is required "
                                f"({description}): give {name}:=VALUE")
        scope.variables[name] = self._value(element, "default", scope)

    def _let(self, element: _Element, scope: _Scope) -> None:
        scope.variables[self._value(element, "name", scope)] = \
            self._value(element, "value", scope)

    def _set_env(self, element: _Element, scope: _Scope) -> None:
        scope.environment[self._value(element, "name", scope)] = \
            self._value(element, "value", scope)

    def _group(self, element: _Element, scope: _Scope) -> None:
        scoped = element.attrs.get("scoped", "true").strip().lower()
        if scoped not in ("true", "false"):
            self._fail(element, f"scoped={scoped!r}: true or false")
        self._actions(element.children, scope.copy() if scoped == "true" else scope)

    def _include(self, element: _Element, scope: _Scope) -> None:
        arguments = []
        for child in element.children:
            arguments.append((self._value(child, "name", scope),
                              self._value(child, "value", scope)))
        raw = element.attrs["file"]
        named = re.fullmatch(r"\$\(find-pkg-share ([\w-]+)\)/launch/[^/$]+", raw)
        try:
            file = self._evaluate(_parse_template(raw), scope)
        except _PackageMissing as exc:
            self._skip(element, raw, f"package {exc.package} is not installed", arguments, named)
            return
        except ValueError as exc:
            self._fail(element, f"file={raw!r}: {exc}")
        if not file.endswith(".xml"):
            self._skip(element, file, "bringup runs launch XML only", arguments, named)
            return
        path = Path(file)
        if not path.is_file():
            self._fail(element, f"no launch file {file}")
        scope.variables.update(arguments)         # as ros2 launch: they stay set after it
        self.read_file(path, scope)

    def _skip(self, element, file, reason, arguments, named) -> None:
        self.plan.skipped.append(SkippedInclude(file, reason, tuple(arguments),
                                                self._where(element),
                                                named.group(1) if named else None))

    def _node(self, element: _Element, scope: _Scope) -> None:
        parameters = []
        for param in element.children:
            if "from" in param.attrs:
                if set(param.attrs) != {"from"}:
                    self._fail(param, "<param from=...> takes no name or value")
                parameters.append(self._value(param, "from", scope))
            elif {"name", "value"} <= set(param.attrs):
                parameters.append((self._value(param, "name", scope),
                                   self._value(param, "value", scope)))
            else:
                self._fail(param, "<param> needs from=FILE, or a name and a value")
        respawn = self._boolean(element, "respawn", scope)
        delay = self._value(element, "respawn_delay", scope) \
            if "respawn_delay" in element.attrs else "0"
        try:
            respawn_delay = float(delay)
        except ValueError:
            respawn_delay = -1.0
        if not respawn_delay >= 0.0:
            self._fail(element, f"respawn_delay={delay!r}: a number of seconds >= 0")
        on_exit = self._value(element, "on_exit", scope) if "on_exit" in element.attrs else ""
        if on_exit not in ("", "shutdown"):
            self._fail(element, f"on_exit={on_exit!r}: bringup reads on_exit=\"shutdown\"")
        if respawn and on_exit:
            self._fail(element, "respawn and on_exit=\"shutdown\" together: choose one")
        self.plan.nodes.append(NodeLaunch(
            respawn=respawn, respawn_delay=respawn_delay, shutdown_on_exit=bool(on_exit),
            package=self._value(element, "pkg", scope),
            executable=self._value(element, "exec", scope),
            name=self._value(element, "name", scope) if "name" in element.attrs else None,
            arguments=tuple(shlex.split(self._value(element, "args", scope)))
            if "args" in element.attrs else (),
            parameters=tuple(parameters), environment=dict(scope.environment),
            source=self._where(element)))
