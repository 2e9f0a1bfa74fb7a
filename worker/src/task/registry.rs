//! The tasks pgcem knows, by name: [`crate::registered_tasks`] holds one line per task;
//! [`crate::with_task`] runs generic code on the task a name selects, and
//! [`task_names`] lists them (for `--help` and errors).

/// A task name that no registered task has.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown task '{name}' (known: {})", task_names().join(", "))]
pub struct UnknownTask {
    pub name: String,
}

/// The registered tasks, one line each: `module::Type` of a task folder
/// `worker/src/task/<module>/` and its [`crate::task::plant::PlantTask`]. The line declares
/// the module too (`registered_tasks!(modules)` in `task/mod.rs`), so adding a task
/// touches its folder and this line only (see `docs/tasks.md`).
#[macro_export]
macro_rules! registered_tasks {
    ($($mode:tt)*) => {
        $crate::__each_task! {($($mode)*)
            push::PushModel,
            pusht::PushTModel,
        }
    };
}

/// The expansions of [`registered_tasks`]; use [`with_task`] and [`task_names`].
#[doc(hidden)]
#[macro_export]
macro_rules! __each_task {
    ((modules) $($module:ident::$task:ident,)*) => {
        $(pub mod $module;)*
    };
    ((names) $($module:ident::$task:ident,)*) => {
        [$(<$crate::task::$module::$task as $crate::task::Task>::NAME),*]
    };
    ((dispatch $name:expr, $T:ident, $body:expr) $($module:ident::$task:ident,)*) => {{
        let name: &str = $name;
        $(
            if name == <$crate::task::$module::$task as $crate::task::Task>::NAME {
                #[allow(dead_code)]
                type $T = $crate::task::$module::$task;
                Ok($body)
            } else
        )*
        {
            Err($crate::task::registry::UnknownTask { name: name.to_owned() })
        }
    }};
}

/// Evaluates `body` with the type `T` set to the registered task called `name`:
/// `with_task!(name, T => run::<T>(...))` is `Ok(body)`, or `Err(UnknownTask)`.
#[macro_export]
macro_rules! with_task {
    ($name:expr, $T:ident => $body:expr) => {
        $crate::registered_tasks!(dispatch $name, $T, $body)
    };
}

/// The names of the registered tasks, in registration order.
pub fn task_names() -> Vec<&'static str> {
    crate::registered_tasks!(names).to_vec()
}

/// Checks that `name` is a registered task.
pub fn check_task_name(name: &str) -> Result<(), UnknownTask> {
    if task_names().contains(&name) {
        Ok(())
    } else {
        Err(UnknownTask { name: name.to_owned() })
    }
}
