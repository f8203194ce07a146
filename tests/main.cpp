#define CATCH_CONFIG_RUNNER
#include "helpers.h"

#include <catch2/catch.hpp>
#include <openvdb/openvdb.h>

namespace {

/// Gives every test case its own temporary directory (helpers.h temp_dir): removed when the case passes,
/// kept for inspection when it fails.
struct TempDirListener : Catch::TestEventListenerBase
{
    using TestEventListenerBase::TestEventListenerBase;
    void testCaseEnded(const Catch::TestCaseStats& stats) override
    {
        vdb_isofit::test::end_test_case_temp(stats.totals.assertions.allOk() && !stats.aborting);
    }
};

} // namespace

CATCH_REGISTER_LISTENER(TempDirListener)

int main(int argc, char* argv[])
{
    openvdb::initialize();
    return Catch::Session().run(argc, argv);
}
