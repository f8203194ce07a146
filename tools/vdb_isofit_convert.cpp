// vdb_isofit_convert: the companion tool that writes a scan as the .vdb vdb_isofit would read from it
// (vdb_isofit also reads the scan directly; the .vdb is for other OpenVDB tools, Blender, Houdini).
//
//   vdb_isofit_convert INPUT OUTPUT.vdb [--name NAME] [--iso V] [--series UID] [--quiet]
//
// INPUT is any file or DICOM folder scan_io.h reads. The output holds one FloatGrid (default name
// "density", class fog volume) with the scan's values in RAS world coordinates (mm): its voxel size
// (anisotropic voxels kept as they are), its origin, an oblique scan's rotation (AffineMap), and metadata
// naming the source and the frame ("world_frame" = RAS). With --iso the iso-value is stored as float metadata "iso_value".
// Exit status: 0 done, 2 usage error, 1 any other error (one line on stderr, no output file).
#include "cli_args.h"
#include "vdb_isofit/output_file.h"
#include "vdb_isofit/vdb_io.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/scan_io.h"

#include <openvdb/openvdb.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <string>
#include <unistd.h>

namespace {

const char* kUsage =
    "usage: vdb_isofit_convert INPUT OUTPUT.vdb [--name NAME] [--iso V] [--series UID] [--quiet]\n"
    "  INPUT    a scan: NIfTI (.nii, .nii.gz, .hdr/.img), NRRD (.nrrd, .nhdr), MetaImage (.mha, .mhd),\n"
    "           MINC (.mnc), DICOM (a file, or a folder holding a series), INR (.inr, .inr.gz)\n"
    "  --name   name of the grid written (default: density)\n"
    "  --iso V  store V as the float metadata 'iso_value' of the grid (vdb_isofit's --iso still wins)\n"
    "  --series UID  DICOM folder with several series: the one to convert (the error lists them)\n"
    "  --quiet  print nothing on success\n"
    "examples:\n"
    "  vdb_isofit_convert ch2bet.nii.gz brain.vdb --iso 16\n"
    "  vdb_isofit_convert skull_2.9.inr skull.vdb --iso 2.9 && vdb_isofit skull.vdb -o skull.ply\n";

using vdb_isofit::cli::UsageError;

} // namespace

int main(int argc, char* argv[])
{
    vdb_isofit::install_signal_cleanup();  // SIGINT/SIGTERM/SIGHUP leave no temporary output file
    std::string input, output;
    vdb_isofit::ScanReadOptions readOptions;
    bool quiet = false, haveIso = false;
    double iso = 0.0;
    try {
        vdb_isofit::cli::Args a(argc, argv);
        while (a.next()) {
            if (a.is("-h", "--help")) {
                std::cout << kUsage;
                return 0;
            } else if (a.is("--name")) {
                readOptions.gridName = a.value();
                if (readOptions.gridName.empty()) throw UsageError("--name needs a non-empty name");
            } else if (a.is("--iso")) {
                iso = a.number();
                haveIso = true;
            } else if (a.is("--series")) {
                readOptions.series = a.value();
            } else if (a.is("--quiet", "-q")) {
                quiet = true;
            } else {
                a.positional({&input, &output});
            }
        }
        if (input.empty() || output.empty()) throw UsageError("need INPUT and OUTPUT.vdb");
    } catch (const UsageError& e) {
        std::cerr << "vdb_isofit_convert: " << e.what() << "\n" << kUsage;
        return 2;
    }

    try {
        openvdb::initialize();
        const vdb_isofit::ScanVolume vol = vdb_isofit::read_scan(input, readOptions);
        const auto& info = vol.info;
        vol.grid->insertMeta("source_file", openvdb::StringMetadata(std::filesystem::path(input).filename()));
        vol.grid->insertMeta("source_format", openvdb::StringMetadata(info.format));
        vol.grid->insertMeta("source_data_type", openvdb::StringMetadata(info.dataType));
        if (haveIso) vol.grid->insertMeta("iso_value", openvdb::FloatMetadata(float(iso)));
        if (haveIso && (iso <= info.minValue || iso >= info.maxValue))
            std::cerr << "vdb_isofit_convert: warning: iso " << iso << " is outside the value range ["
                      << info.minValue << ", " << info.maxValue << "]: no surface\n";

        // A failed or interrupted run leaves no output and no temporary file (output_file.h).
        vdb_isofit::write_vdb(output, openvdb::GridCPtrVec{vol.grid});  // temporary + checked writes + rename
        if (!quiet) {
            std::cerr << "vdb_isofit_convert: " << input << " (" << info.format << ", " << info.dataType
                      << (info.bigEndian ? " big endian" : "") << ", " << info.dims[0] << "x" << info.dims[1] << "x"
                      << info.dims[2] << ", voxel " << info.voxelSize[0] << " x " << info.voxelSize[1] << " x "
                      << info.voxelSize[2] << ", origin (" << info.origin[0] << ", " << info.origin[1] << ", "
                      << info.origin[2] << ") from " << info.transformSource << ", values [" << info.minValue
                      << ", " << info.maxValue << "], " << info.activeVoxels << " active voxels) -> " << output
                      << " grid '" << vol.grid->getName() << "'\n";
            for (const auto& note : info.notes) std::cerr << "vdb_isofit_convert: note: " << note << "\n";
        }
        return 0;
    } catch (const std::exception& e) {
        std::cerr << "vdb_isofit_convert: " << e.what() << "\n";
        return 1;
    }
}
